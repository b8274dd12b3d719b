//! Reductions against the reference: every axis of rank-3 and rank-4 tensors
//! with odd sizes, every kernel variant on the innermost axis, keepdim,
//! argmax with ties, and the error cases.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::reduce::{max_with_index, reduce, reduce_with, sum, ReduceOp, RowVariant};
use latentact::Tensor;
use latentact_reference::reduce as reference;

// f32 sums of up to ~4k values in [-1, 1): the serial and tree orders both
// stay well inside 1e-4 absolute of the f64 sum. Max is exact.
const ATOL: f32 = 1e-4;
const RTOL: f32 = 1e-5;

fn tolerance(op: ReduceOp) -> (f32, f32) {
    match op {
        ReduceOp::Max => (0.0, 0.0),
        _ => (ATOL, RTOL),
    }
}

const OPS: [(ReduceOp, &str); 3] = [
    (ReduceOp::Sum, "sum"),
    (ReduceOp::Mean, "mean"),
    (ReduceOp::Max, "max"),
];

fn variants() -> Vec<RowVariant> {
    RowVariant::available(&ctx())
}

fn check(shape: &[usize], axis: usize, variant: Option<RowVariant>, seed: u64) {
    let ctx = ctx();
    let data = rand_vec(shape.iter().product(), seed);
    let x = Tensor::from_slice(&ctx, &data, shape).unwrap();
    for (op, name) in OPS {
        let what = format!("{name} axis {axis} of {shape:?} ({variant:?})");
        let want_index = op == ReduceOp::Max;
        let (y, index) = reduce_with(&x, axis as isize, op, false, want_index, variant)
            .unwrap_or_else(|e| panic!("{what}: {e}"));
        let (want, want_idx, want_shape) = reference::reduce(&data, shape, axis, name);
        assert_eq!(y.shape(), &want_shape[..], "{what}");
        let (atol, rtol) = tolerance(op);
        assert_close(&what, &y.to_vec().unwrap(), &want, atol, rtol);
        if let Some(index) = index {
            assert_eq!(index.to_vec_u32().unwrap(), want_idx, "{what}: argmax");
        }
    }
}

#[test]
fn every_axis_of_rank3_and_rank4() {
    // Odd sizes, plus inner sizes that are multiples of 4 (the vec4
    // strided kernel) and aligned rows (the vec4 row kernel).
    for shape in [
        &[3usize, 5, 7][..],
        &[2, 3, 5, 7],
        &[1, 17, 1, 33],
        &[4, 1, 9],
        &[5, 3, 8],
        &[3, 9, 4, 2],
    ] {
        for axis in 0..shape.len() {
            check(shape, axis, None, 7 + axis as u64);
        }
    }
}

#[test]
fn innermost_axis_every_variant() {
    // Row lengths around the workgroup sizes (64, 256) and a long one.
    for (rows, n) in [
        (1, 1),
        (3, 7),
        (5, 63),
        (2, 64),
        (7, 257),
        (2, 1000),
        (1, 4099),
        (130, 33),
    ] {
        for v in variants() {
            check(&[rows, n], 1, Some(v), (rows * n) as u64);
        }
    }
}

#[test]
fn many_rows_use_the_2d_grid() {
    // More rows than one grid dimension holds, for the row-per-workgroup
    // kernels (70000 workgroups).
    for v in variants() {
        check(&[70000, 3], 1, Some(v), 3);
    }
}

#[test]
fn keepdim_and_negative_axis() {
    let ctx = ctx();
    let data = rand_vec(2 * 3 * 4, 1);
    let x = Tensor::from_slice(&ctx, &data, &[2, 3, 4]).unwrap();
    let y = reduce(&x, -2, ReduceOp::Mean, true).unwrap();
    assert_eq!(y.shape(), &[2, 1, 4]);
    let (want, _, _) = reference::reduce(&data, &[2, 3, 4], 1, "mean");
    assert_close("mean keepdim", &y.to_vec().unwrap(), &want, ATOL, RTOL);
    let total = sum(&sum(&x, 0, false).unwrap(), 0, false).unwrap();
    assert_eq!(total.shape(), &[4]);
}

#[test]
fn argmax_takes_the_first_of_equal_maxima() {
    let ctx = ctx();
    // Row 0: max 3 at 2 and 5; row 1: all equal; row 2: max at the end;
    // rows are 300 long so the row kernels split them over invocations.
    let n = 300;
    let mut data = vec![0.0f32; 3 * n];
    data[2] = 3.0;
    data[5] = 3.0;
    data[n..2 * n].fill(-2.0);
    data[2 * n + n - 1] = 1.0;
    let x = Tensor::from_slice(&ctx, &data, &[3, n]).unwrap();
    for v in variants() {
        let (_, index) = reduce_with(&x, 1, ReduceOp::Max, false, true, Some(v)).unwrap();
        assert_eq!(
            index.unwrap().to_vec_u32().unwrap(),
            vec![2, 0, n as u32 - 1],
            "{v:?}"
        );
    }
    // A tie spread across the 64- or 256-wide slices: indices 1 and 257.
    let mut data = vec![0.0f32; 600];
    data[257] = 5.0;
    data[1] = 5.0;
    let x = Tensor::from_slice(&ctx, &data, &[600]).unwrap();
    let (value, index) = max_with_index(&x, 0, true).unwrap();
    assert_eq!(index.shape(), &[1]);
    assert_eq!(
        (value.to_vec().unwrap(), index.to_vec_u32().unwrap()),
        (vec![5.0], vec![1])
    );
}

#[test]
fn errors_name_the_shapes() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[2, 3]);
    let err = reduce(&x, 2, ReduceOp::Sum, false).unwrap_err().to_string();
    assert!(err.contains("[2, 3]") && err.contains("axis 2"), "{err}");
    let err = reduce(&x, -3, ReduceOp::Sum, false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("out of range"), "{err}");
    let err = reduce_with(&x, 0, ReduceOp::Sum, false, false, Some(RowVariant::Rows))
        .unwrap_err()
        .to_string();
    assert!(err.contains("innermost"), "{err}");
    let empty = Tensor::zeros(&ctx, &[2, 0]);
    let err = reduce(&empty, 1, ReduceOp::Max, false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("empty") && err.contains("[2, 0]"), "{err}");
    let u = Tensor::from_u32(&ctx, &[1, 2], &[2]).unwrap();
    assert!(reduce(&u, 0, ReduceOp::Sum, false).is_err());
}

#[test]
fn kernel_run_ops() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let data = rand_vec(3 * 4, 11);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert(
        "x".into(),
        Tensor::from_slice(&ctx, &data, &[3, 4]).unwrap(),
    );
    let mut attrs = Attrs::default();
    attrs.set("axis", 0);
    attrs.set("keepdim", "true");
    let out = (find("max").unwrap().run)(&inputs, &attrs).unwrap();
    let (want, want_idx, _) = reference::reduce(&data, &[3, 4], 0, "max");
    assert_eq!((out[0].0.as_str(), out[1].0.as_str()), ("y", "index"));
    assert_eq!(out[0].1.shape(), &[1, 4]);
    assert_eq!(out[0].1.to_vec().unwrap(), want);
    assert_eq!(out[1].1.to_vec_u32().unwrap(), want_idx);
    for (name, op) in [("sum", "sum"), ("mean", "mean")] {
        let out = (find(name).unwrap().run)(&inputs, &Attrs::default()).unwrap();
        let (want, _, _) = reference::reduce(&data, &[3, 4], 1, op);
        assert_close(name, &out[0].1.to_vec().unwrap(), &want, ATOL, RTOL);
    }
}
