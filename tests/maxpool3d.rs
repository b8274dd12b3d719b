//! maxpool3d (kernel 2, stride 2) against the reference on even and odd
//! volumes, with exact values and argmax indices, ties, and error cases.

mod common;

use common::{ctx, rand_vec};
use latentact::ops::maxpool3d::{maxpool3d, maxpool3d_with, MaxPoolVariant};
use latentact::runtime::KernelVariant;
use latentact::Tensor;
use latentact_reference::maxpool3d as reference;

#[test]
fn values_and_indices_match_reference() {
    let ctx = ctx();
    // Widths multiple of 4 also run the X4 variant, width 16 the Row16 one
    // (on CPU adapters; odd depth and height leave a row unread).
    let shapes: [[usize; 5]; 10] = [
        [1, 1, 2, 2, 2],
        [2, 3, 3, 3, 3],
        [1, 2, 5, 6, 7],
        [2, 4, 16, 16, 16],
        [1, 1, 2, 9, 4],
        [3, 2, 7, 2, 5],
        [1, 17, 4, 4, 3],
        [2, 3, 5, 3, 8],
        [1, 2, 3, 7, 12],
        [2, 3, 5, 3, 16],
    ];
    for (k, &shape) in shapes.iter().enumerate() {
        let x = rand_vec(shape.iter().product(), 40 + k as u64);
        let t = Tensor::from_slice(&ctx, &x, &shape).unwrap();
        let out = maxpool3d(&t).unwrap();
        let (want_v, want_i, want_shape) = reference::maxpool3d(&x, shape);
        assert_eq!(out.values.shape(), &want_shape[..], "{shape:?}");
        assert_eq!(out.indices.shape(), &want_shape[..], "{shape:?}");
        // A max is one of the inputs: exact equality.
        assert_eq!(out.values.to_vec().unwrap(), want_v, "values {shape:?}");
        assert_eq!(
            out.indices.to_vec_u32().unwrap(),
            want_i,
            "indices {shape:?}"
        );
    }
}

#[test]
fn ties_and_negative_values_pick_the_first_maximum() {
    let ctx = ctx();
    // Two windows of one 2x2x4 volume: the left one all -3 (tie everywhere),
    // the right one with the max 7 twice, at (0,1,3) and (1,0,2).
    let mut x = vec![-3.0f32; 16];
    for (z, y, xx, v) in [
        (0, 0, 2, -5.0),
        (0, 1, 3, 7.0),
        (1, 0, 2, 7.0),
        (1, 1, 3, 1.0),
    ] {
        x[(z * 2 + y) * 4 + xx] = v;
    }
    let t = Tensor::from_slice(&ctx, &x, &[1, 1, 2, 2, 4]).unwrap();
    // Row16 needs width 16: the same volume padded with -9 to the right,
    // whose six extra windows all pick their first element.
    let mut wide = vec![-9.0f32; 64];
    for r in 0..4 {
        wide[r * 16..r * 16 + 4].copy_from_slice(&x[r * 4..r * 4 + 4]);
    }
    let t16 = Tensor::from_slice(&ctx, &wide, &[1, 1, 2, 2, 16]).unwrap();
    for &v in MaxPoolVariant::all() {
        if v == MaxPoolVariant::Row16 {
            let out = maxpool3d_with(&t16, Some(v)).unwrap();
            let values = out.values.to_vec().unwrap();
            assert_eq!(values[..2], [-3.0, 7.0], "{v:?}");
            let idx = out.indices.to_vec_u32().unwrap();
            assert_eq!(idx, vec![0, 19, 4, 6, 8, 10, 12, 14], "{v:?}");
            continue;
        }
        let out = maxpool3d_with(&t, Some(v)).unwrap();
        assert_eq!(out.values.to_vec().unwrap(), vec![-3.0, 7.0], "{v:?}");
        assert_eq!(out.indices.to_vec_u32().unwrap(), vec![0, 7], "{v:?}");
    }
    // -inf everywhere: the first element, in every variant.
    let t = Tensor::full(&ctx, f32::NEG_INFINITY, &[1, 1, 2, 2, 4]);
    let t16 = Tensor::full(&ctx, f32::NEG_INFINITY, &[1, 1, 2, 2, 16]);
    for &v in MaxPoolVariant::all() {
        let (t, want) = if v == MaxPoolVariant::Row16 {
            (&t16, (0..8).map(|i| 2 * i).collect::<Vec<u32>>())
        } else {
            (&t, vec![0, 2])
        };
        let out = maxpool3d_with(t, Some(v)).unwrap();
        assert_eq!(out.indices.to_vec_u32().unwrap(), want, "{v:?}");
    }
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let err = maxpool3d(&Tensor::zeros(&ctx, &[1, 2, 1, 4, 4]))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("[1, 2, 1, 4, 4]") && err.contains("at least 2"),
        "{err}"
    );
    let err = maxpool3d(&Tensor::zeros(&ctx, &[2, 4, 4, 4]))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("[2, 4, 4, 4]") && err.contains("[N, C, D, H, W]"),
        "{err}"
    );
}

#[test]
fn cli_op_returns_values_and_indices() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let x = rand_vec(2 * 3 * 5 * 4 * 8, 77);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert(
        "x".into(),
        Tensor::from_slice(&ctx, &x, &[2, 3, 5, 4, 8]).unwrap(),
    );
    let out = (find("maxpool3d").unwrap().run)(&inputs, &Attrs::default()).unwrap();
    let (want_v, want_i, _) = reference::maxpool3d(&x, [2, 3, 5, 4, 8]);
    let names: Vec<&str> = out.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["y", "indices"]);
    assert_eq!(out[0].1.to_vec().unwrap(), want_v);
    assert_eq!(out[1].1.to_vec_u32().unwrap(), want_i);
}
