//! Layer norm against the reference: row lengths around and off the
//! workgroup and vec4 sizes, every kernel variant, with and without weight
//! and bias, a large common offset, higher rank, and the error cases.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::layernorm::{layer_norm, layer_norm_with, DEFAULT_EPS};
use latentact::ops::reduce::RowVariant;
use latentact::Tensor;
use latentact_reference::layernorm as reference;

// y is O(1) (times weight); f32 sums over <= 4099 values. rstd is up to
// 1/sqrt(eps) ~ 316 for constant rows, hence its relative tolerance.
const ATOL: f32 = 1e-5;
const RTOL: f32 = 1e-4;

fn check(data: &[f32], shape: &[usize], affine: (bool, bool), variant: Option<RowVariant>) {
    let ctx = ctx();
    let n = *shape.last().unwrap();
    let what = format!("{shape:?} weight/bias {affine:?} {variant:?}");
    let w: Vec<f32> = rand_vec(n, 77).iter().map(|v| v + 1.0).collect();
    let b = rand_vec(n, 78);
    let x = Tensor::from_slice(&ctx, data, shape).unwrap();
    let tw = Tensor::from_slice(&ctx, &w, &[n]).unwrap();
    let tb = Tensor::from_slice(&ctx, &b, &[n]).unwrap();
    let out = layer_norm_with(
        &x,
        affine.0.then_some(&tw),
        affine.1.then_some(&tb),
        DEFAULT_EPS,
        variant,
    )
    .unwrap_or_else(|e| panic!("{what}: {e}"));
    let (y, mean, rstd) = reference::layer_norm(
        data,
        n,
        affine.0.then_some(&w[..]),
        affine.1.then_some(&b[..]),
        DEFAULT_EPS,
    );
    assert_eq!(out.y.shape(), shape, "{what}");
    assert_eq!(out.mean.shape(), &shape[..shape.len() - 1], "{what}");
    assert_close(
        &format!("y {what}"),
        &out.y.to_vec().unwrap(),
        &y,
        ATOL,
        RTOL,
    );
    assert_close(
        &format!("mean {what}"),
        &out.mean.to_vec().unwrap(),
        &mean,
        ATOL,
        RTOL,
    );
    assert_close(
        &format!("rstd {what}"),
        &out.rstd.to_vec().unwrap(),
        &rstd,
        0.0,
        RTOL,
    );
}

#[test]
fn row_lengths_and_variants() {
    for (rows, n) in [
        (3, 1),
        (5, 4),
        (4, 7),
        (3, 33),
        (2, 64),
        (3, 257),
        (2, 512),
        (2, 1000),
        (1, 4099),
        (130, 30),
    ] {
        let data = rand_vec(rows * n, n as u64);
        check(&data, &[rows, n], (true, true), None);
        for v in RowVariant::available(&ctx()) {
            check(&data, &[rows, n], (true, true), Some(v));
        }
    }
}

#[test]
fn weight_and_bias_are_optional() {
    for n in [12, 13] {
        let data = rand_vec(6 * n, 3);
        for affine in [(false, false), (true, false), (false, true)] {
            for v in RowVariant::available(&ctx()) {
                check(&data, &[6, n], affine, Some(v));
            }
        }
    }
}

#[test]
fn large_common_offset_keeps_precision() {
    // Rows of std ~0.6 around 1000: E[x^2] - mean^2 would lose everything.
    for n in [40, 1000, 1001] {
        let data: Vec<f32> = rand_vec(3 * n, 4).iter().map(|v| v + 1000.0).collect();
        for v in RowVariant::available(&ctx()) {
            check(&data, &[3, n], (true, true), Some(v));
        }
    }
}

#[test]
fn higher_rank_normalises_the_last_axis() {
    let data = rand_vec(2 * 3 * 17, 5);
    check(&data, &[2, 3, 17], (true, true), None);
    check(&data, &[2, 3, 1, 17], (false, true), None);
}

#[test]
fn errors_name_the_shapes() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[4, 6]);
    let w = Tensor::zeros(&ctx, &[5]);
    let err = layer_norm(&x, Some(&w), None, DEFAULT_EPS)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("[4, 6]") && err.contains("weight [5]"),
        "{err}"
    );
    let b = Tensor::zeros(&ctx, &[6, 1]);
    let err = layer_norm(&x, None, Some(&b), DEFAULT_EPS)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("bias [6, 1]"), "{err}");
    assert!(layer_norm(&x, None, None, -1.0).is_err());
}

#[test]
fn kernel_run_op() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let data = rand_vec(3 * 10, 13);
    let w = rand_vec(10, 14);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert(
        "x".into(),
        Tensor::from_slice(&ctx, &data, &[3, 10]).unwrap(),
    );
    inputs.tensors.insert(
        "weight".into(),
        Tensor::from_slice(&ctx, &w, &[10]).unwrap(),
    );
    let mut attrs = Attrs::default();
    attrs.set("eps", 0.5);
    let out = (find("layer_norm").unwrap().run)(&inputs, &attrs).unwrap();
    let (y, mean, rstd) = reference::layer_norm(&data, 10, Some(&w), None, 0.5);
    let names: Vec<&str> = out.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["y", "mean", "rstd"]);
    assert_close("y", &out[0].1.to_vec().unwrap(), &y, ATOL, RTOL);
    assert_close("mean", &out[1].1.to_vec().unwrap(), &mean, ATOL, RTOL);
    assert_close("rstd", &out[2].1.to_vec().unwrap(), &rstd, 0.0, RTOL);
}
