//! VQ nearest-neighbour search against the f64 direct-sum reference: D with
//! and without the vec4 path, N and K not multiples of the 4x4 block, exact
//! hand-made ties (lowest index wins), and error cases.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::vq::{
    argmin_rows, vq_distances, vq_distances_with, vq_nearest, vq_nearest_with_distances, VqVariant,
};
use latentact::Tensor;
use latentact_reference::vq as reference;

/// Distances of values in [-1, 1] are sums of D terms (||x||^2 + ||c||^2 is up
/// to 2D) evaluated in f32 in the expanded form: allow 4e-6 per dimension.
fn atol(d: usize) -> f32 {
    4e-6 * d as f32
}
const RTOL: f32 = 1e-5;

#[test]
fn distances_and_argmin_match_reference() {
    let ctx = ctx();
    let shapes = [
        (1, 1, 1),
        (7, 5, 3),
        (17, 33, 8),
        (33, 17, 13),
        (65, 130, 64),
        (130, 7, 32),
        (5, 65, 130),
    ];
    for (s, &(n, k, d)) in shapes.iter().enumerate() {
        let x = rand_vec(n * d, 60 + s as u64);
        let c = rand_vec(k * d, 70 + s as u64);
        let tx = Tensor::from_slice(&ctx, &x, &[n, d]).unwrap();
        let tc = Tensor::from_slice(&ctx, &c, &[k, d]).unwrap();
        let (idx, dist) = vq_nearest_with_distances(&tx, &tc).unwrap();
        assert_eq!(dist.shape(), &[n, k]);
        assert_eq!(idx.shape(), &[n]);
        let want = reference::sq_distances(&x, n, d, &c, k);
        let want_idx = reference::argmin_rows(&want, n, k);
        let want_f32: Vec<f32> = want.iter().map(|&v| v as f32).collect();
        let what = format!("vq n={n} k={k} d={d}");
        assert_close(&what, &dist.to_vec().unwrap(), &want_f32, atol(d), RTOL);
        // The chosen code must be optimal up to the distance tolerance; where
        // the reference's best is clear of rounding it must be the same code.
        let got_idx = idx.to_vec_u32().unwrap();
        let mut same = 0;
        for r in 0..n {
            let (g, w) = (got_idx[r] as usize, want_idx[r] as usize);
            assert!(g < k, "{what}: row {r} index {g} out of range");
            let excess = want[r * k + g] - want[r * k + w];
            assert!(
                excess <= atol(d) as f64,
                "{what}: row {r} picked code {g} (dist {}) over {w} (dist {})",
                want[r * k + g],
                want[r * k + w]
            );
            same += (g == w) as usize;
        }
        assert!(same * 10 >= n * 9, "{what}: only {same}/{n} indices agree");
        // vq_nearest alone gives the same indices.
        assert_eq!(vq_nearest(&tx, &tc).unwrap().to_vec_u32().unwrap(), got_idx);
        // Every variant that takes this D gives the same distances.
        let variants: &[VqVariant] = if d % 4 == 0 {
            &[VqVariant::R4C4, VqVariant::R12C8, VqVariant::Matmul]
        } else {
            &[VqVariant::R4C4, VqVariant::Matmul]
        };
        for &v in variants {
            let got = vq_distances_with(&tx, &tc, Some(v))
                .unwrap()
                .to_vec()
                .unwrap();
            assert_close(&format!("{what} {v:?}"), &got, &want_f32, atol(d), RTOL);
        }
    }
}

#[test]
fn exact_ties_go_to_the_lowest_index() {
    let ctx = ctx();
    // D = 8 (vec4 path) and D = 3 (scalar path). Integer-valued data keeps every
    // distance exact in f32. Codes: +-e_a for each axis a, then duplicates of
    // codes 2 and 5 at indices 2D and 2D+1 (other 4x4 blocks).
    for d in [8usize, 3] {
        let k = 2 * d + 2;
        let mut c = vec![0.0f32; k * d];
        for a in 0..d {
            c[(2 * a) * d + a] = 1.0;
            c[(2 * a + 1) * d + a] = -1.0;
        }
        let dup = |c: &mut Vec<f32>, from: usize, to: usize| {
            for i in 0..d {
                c[to * d + i] = c[from * d + i];
            }
        };
        dup(&mut c, 5, 2 * d);
        dup(&mut c, 2, 2 * d + 1);
        // Rows: the origin (all 2D unit codes tie at 1), +e_2 far side
        // (code 5 = -e_2 is duplicated later: nearest is code 4 = +e_2 exactly),
        // 3*(-e_2) (nearest -e_2: code 5 and its duplicate 2D tie), and
        // 2*e_1 (nearest e_1 = code 2, duplicated at 2D+1).
        let mut x = vec![0.0f32; 4 * d];
        x[d + 2] = 1.0;
        x[2 * d + 2] = -3.0;
        x[3 * d + 1] = 2.0;
        let tx = Tensor::from_slice(&ctx, &x, &[4, d]).unwrap();
        let tc = Tensor::from_slice(&ctx, &c, &[k, d]).unwrap();
        let (want_idx, want_dist) = reference::nearest(&x, 4, d, &c, k);
        assert_eq!(want_idx, vec![0, 4, 5, 2], "reference d={d}");
        let variants: &[VqVariant] = if d % 4 == 0 {
            &[VqVariant::R4C4, VqVariant::R12C8, VqVariant::Matmul]
        } else {
            &[VqVariant::R4C4, VqVariant::Matmul]
        };
        for &v in variants {
            let dist = vq_distances_with(&tx, &tc, Some(v)).unwrap();
            let idx = argmin_rows(&dist).unwrap();
            assert_eq!(idx.to_vec_u32().unwrap(), vec![0, 4, 5, 2], "d={d} {v:?}");
            assert_eq!(
                dist.to_vec().unwrap(),
                want_dist,
                "d={d} {v:?}: exact distances"
            );
        }
        let (idx, _) = vq_nearest_with_distances(&tx, &tc).unwrap();
        assert_eq!(idx.to_vec_u32().unwrap(), vec![0, 4, 5, 2], "d={d} default");
    }
    // argmin_rows on its own: a row of equal values and a row with the
    // minimum repeated.
    let t = Tensor::from_slice(&ctx, &[3.0, 3.0, 3.0, 5.0, 5.0, 1.0, 2.0, 1.0], &[2, 4]).unwrap();
    assert_eq!(argmin_rows(&t).unwrap().to_vec_u32().unwrap(), vec![0, 1]);
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[4, 8]);
    let err = vq_distances(&x, &Tensor::zeros(&ctx, &[16, 7]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("[4, 8]") && err.contains("[16, 7]") && err.contains("D = 7"),
        "{err}"
    );
    let err = vq_nearest(
        &Tensor::zeros(&ctx, &[4, 2, 4]),
        &Tensor::zeros(&ctx, &[16, 4]),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("[4, 2, 4]") && err.contains("[N, D]"), "{err}");
    let err = vq_nearest(&x, &Tensor::zeros(&ctx, &[0, 8]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("[0, 8]") && err.contains("empty"), "{err}");
    let err = vq_distances_with(
        &Tensor::zeros(&ctx, &[2, 3]),
        &Tensor::zeros(&ctx, &[5, 3]),
        Some(VqVariant::R12C8),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("[2, 3]") && err.contains("R12C8"), "{err}");
}

#[test]
fn cli_op_returns_indices_and_distances() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let (n, k, d) = (9, 11, 12);
    let x = rand_vec(n * d, 31);
    let c = rand_vec(k * d, 32);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs
        .tensors
        .insert("x".into(), Tensor::from_slice(&ctx, &x, &[n, d]).unwrap());
    inputs.tensors.insert(
        "codebook".into(),
        Tensor::from_slice(&ctx, &c, &[k, d]).unwrap(),
    );
    let out = (find("vq_nearest").unwrap().run)(&inputs, &Attrs::default()).unwrap();
    let names: Vec<&str> = out.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["indices", "distances"]);
    let (want_idx, want_dist) = reference::nearest(&x, n, d, &c, k);
    assert_eq!(out[0].1.to_vec_u32().unwrap(), want_idx);
    assert_close(
        "cli vq",
        &out[1].1.to_vec().unwrap(),
        &want_dist,
        atol(d),
        RTOL,
    );
    // A missing input is named.
    inputs.tensors.remove("codebook");
    let err = (find("vq_nearest").unwrap().run)(&inputs, &Attrs::default())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("codebook"), "{err}");
}
