//! Elementwise kernels against the reference, including broadcasting shapes
//! and sizes that are not multiples of the 256-wide workgroup.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::elementwise::{binary, unary, Binary, Unary};
use latentact::Tensor;
use latentact_reference::elementwise as reference;

const ATOL: f32 = 1e-6;
const RTOL: f32 = 1e-5;

#[test]
fn unary_ops_match_reference() {
    let ctx = ctx();
    for &n in &[1usize, 255, 257, 1000] {
        let x = rand_vec(n, n as u64);
        let pos: Vec<f32> = x.iter().map(|v| v.abs() + 0.1).collect();
        let cases: &[(Unary, &str, f32, bool)] = &[
            (Unary::Neg, "neg", 0.0, false),
            (Unary::Exp, "exp", 0.0, false),
            (Unary::Log, "log", 0.0, true),
            (Unary::Sqrt, "sqrt", 0.0, true),
            (Unary::Rsqrt, "rsqrt", 0.0, true),
            (Unary::Abs, "abs", 0.0, false),
            (Unary::Relu, "relu", 0.0, false),
            (Unary::Sigmoid, "sigmoid", 0.0, false),
            (Unary::Tanh, "tanh", 0.0, false),
            (Unary::Gelu, "gelu", 0.0, false),
            (Unary::Silu, "silu", 0.0, false),
            (Unary::Square, "square", 0.0, false),
            (Unary::Recip, "recip", 0.0, true),
            (Unary::AddScalar(0.25), "add_scalar", 0.25, false),
            (Unary::MulScalar(-3.0), "mul_scalar", -3.0, false),
            (Unary::PowScalar(1.5), "pow_scalar", 1.5, true),
            (Unary::ClampMin(0.1), "clamp_min", 0.1, false),
            (Unary::ClampMax(0.1), "clamp_max", 0.1, false),
            (Unary::GreaterThan(0.0), "gt", 0.0, false),
        ];
        for &(op, name, alpha, positive) in cases {
            let input = if positive { &pos } else { &x };
            let t = Tensor::from_slice(&ctx, input, &[n]).unwrap();
            let got = unary(&t, op).unwrap().to_vec().unwrap();
            let want = reference::unary(input, name, alpha);
            assert_close(&format!("{name} n={n}"), &got, &want, 2e-6, 2e-5);
        }
    }
}

#[test]
fn binary_broadcasting_matches_reference() {
    let ctx = ctx();
    let shapes: &[(&[usize], &[usize])] = &[
        (&[1], &[1]),
        (&[7], &[7]),
        (&[3, 5], &[5]),
        (&[3, 5], &[3, 1]),
        (&[4, 1, 6], &[3, 1]),
        (&[2, 3, 1, 5], &[1, 3, 4, 1]),
        (&[17, 33], &[17, 33]),
        (&[1], &[2, 3, 4]),
    ];
    for (k, &(sa, sb)) in shapes.iter().enumerate() {
        let a = rand_vec(sa.iter().product(), 10 + k as u64);
        let b: Vec<f32> = rand_vec(sb.iter().product(), 100 + k as u64)
            .iter()
            .map(|v| v + 1.5)
            .collect();
        let ta = Tensor::from_slice(&ctx, &a, sa).unwrap();
        let tb = Tensor::from_slice(&ctx, &b, sb).unwrap();
        for (op, name) in [
            (Binary::Add, "add"),
            (Binary::Sub, "sub"),
            (Binary::Mul, "mul"),
            (Binary::Div, "div"),
            (Binary::Max, "max"),
            (Binary::Min, "min"),
            (Binary::Greater, "gt"),
        ] {
            let out = binary(&ta, &tb, op).unwrap();
            let (want, want_shape) = reference::binary(&a, sa, &b, sb, name);
            assert_eq!(out.shape(), &want_shape[..], "{name} {sa:?} {sb:?}");
            assert_close(
                &format!("{name} {sa:?} {sb:?}"),
                &out.to_vec().unwrap(),
                &want,
                ATOL,
                RTOL,
            );
        }
    }
}

#[test]
fn incompatible_shapes_are_a_clear_error() {
    let ctx = ctx();
    let a = Tensor::zeros(&ctx, &[2, 3]);
    let b = Tensor::zeros(&ctx, &[4]);
    let err = binary(&a, &b, Binary::Add).unwrap_err().to_string();
    assert!(
        err.contains("[2, 3]") && err.contains("[4]") && err.contains("broadcast"),
        "{err}"
    );
}

#[test]
fn large_tensor_uses_2d_grid() {
    // 65535 * 256 + 3 elements: more workgroups than one grid dimension holds.
    let ctx = ctx();
    let n = 65535 * 256 + 3;
    let t = Tensor::full(&ctx, 2.0, &[n]);
    let y = unary(&t, Unary::Square).unwrap().to_vec().unwrap();
    assert!(y.iter().all(|&v| v == 4.0));
}
