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
    // 1000, 272 and 1024: multiples of 4, the vec4 kernel.
    for &n in &[1usize, 255, 257, 1000, 272, 1024] {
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
            (Unary::GeluErf, "gelu_erf", 0.0, false),
            (Unary::Silu, "silu", 0.0, false),
            (Unary::Softplus, "softplus", 0.0, false),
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
        // Every length a multiple of 4: the vec4 kernels.
        (&[5, 12], &[5, 12]),
        (&[6, 8], &[8]),
        (&[8], &[2, 3, 8]),
        (&[1], &[2, 3, 4]),
        // Every length a multiple of 16: the 16-per-invocation kernels.
        (&[4, 16], &[4, 16]),
        (&[3, 32], &[32]),
        (&[16], &[17, 16]),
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

/// Worst error of the device forward against the f64 reference over
/// x = -10..10 (step 0.01), relative to |f(x)| * scale(x) (where |f| > 1e-30).
fn worst_forward(op: Unary, name: &str, scale: impl Fn(f64) -> f64) -> (f32, f64) {
    let ctx = ctx();
    let xs: Vec<f32> = (0..=2000).map(|i| -10.0 + i as f32 * 0.01).collect();
    let t = Tensor::from_slice(&ctx, &xs, &[xs.len()]).unwrap();
    let got = unary(&t, op).unwrap().to_vec().unwrap();
    let mut worst = (0.0f32, 0.0f64);
    for (&x, &g) in xs.iter().zip(&got) {
        let want = reference::apply_unary(name, x as f64, 0.0);
        if want.abs() > 1e-30 {
            let rel = ((g as f64 - want) / want).abs() / scale(x as f64);
            if rel > worst.1 {
                worst = (x, rel);
            }
        }
    }
    worst
}

/// The tanh-GELU forward as x sigmoid(2u): the old 0.5 x (1 + tanh u) kept
/// no digit of 1 + tanh u below x ~ -4 (1% off at -4.3, 0 from about -5.5).
/// What is left is the rounding of the argument 2u = 2c (x + 0.044715 x^3),
/// which e^(2u) turns into a relative error ~ |2u| ulp: the bound is
/// 4e-7 (1 + |2u|) (2.8e-5 at x = -9; the old form was off by 1e-2 at
/// x = -4.3, where this allows 1.1e-5).
#[test]
fn gelu_tanh_forward_is_accurate_at_large_negative_x() {
    let two_u = |x: f64| 2.0 * (2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x.powi(3));
    let (x, rel) = worst_forward(Unary::Gelu, "gelu", |x| 4e-7 * (1.0 + two_u(x).abs()));
    eprintln!("gelu (tanh) forward: worst error {rel:.2} of the bound at x = {x}");
    assert!(
        rel < 1.0,
        "gelu (tanh) forward: error {rel:.2}x the bound at x = {x}"
    );
}

/// Exact GELU x Phi(x) with Phi from the erfc fit in common/activation.wgsl
/// (fractional error < 1.2e-7 in exact arithmetic), against an f64 erf
/// (reference::erf: series / continued fraction): relative error below 2e-6
/// everywhere on [-10, 10].
#[test]
fn gelu_erf_forward_is_accurate_over_minus_ten_to_ten() {
    let (x, rel) = worst_forward(Unary::GeluErf, "gelu_erf", |_| 1.0);
    eprintln!("gelu_erf forward: worst relative error {rel:e} at x = {x}");
    assert!(
        rel < 2e-6,
        "gelu_erf forward: relative error {rel:e} at x = {x}"
    );
}

/// softplus as log(1 + e^x) would round 1 + e^x and keep no digit of e^x
/// below x ~ -17 (and 1e-5 relative error at x = -5); with log1p it is
/// accurate over [-10, 10] up to exp's own error, which Vulkan allows to
/// grow with |x| (3 + 2|x| ulp), so the bound is 1.2e-7 (4 + 2|x|). Past the
/// grid: the tail where softplus(x) = e^x, and PyTorch's threshold at 20.
#[test]
fn softplus_is_accurate_in_both_tails() {
    let (x, rel) = worst_forward(Unary::Softplus, "softplus", |x| {
        1.2e-7 * (4.0 + 2.0 * x.abs())
    });
    eprintln!("softplus forward: worst error {rel:.2} of the bound at x = {x}");
    assert!(
        rel < 1.0,
        "softplus forward: error {rel:.2}x the bound at x = {x}"
    );
    let ctx = ctx();
    let xs = [-80.0f32, -30.0, -17.5, 19.99, 20.0, 20.01, 30.0, 80.0];
    let t = Tensor::from_slice(&ctx, &xs, &[xs.len()]).unwrap();
    let got = unary(&t, Unary::Softplus).unwrap().to_vec().unwrap();
    for (&x, &g) in xs.iter().zip(&got) {
        let want = reference::apply_unary("softplus", x as f64, 0.0);
        let rel = ((g as f64 - want) / want).abs();
        assert!(
            rel < 1.2e-7 * (4.0 + 2.0 * x.abs() as f64),
            "softplus({x}) = {g:e}, want {want:e}"
        );
    }
}
