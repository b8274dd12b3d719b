//! Gradients of the elementwise ops: device backward vs reference backward,
//! reference backward vs central finite differences in f64, and the tape's
//! broadcasting and accumulation on a small composite expression.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::{elementwise as ag, Tape};
use latentact::ops::elementwise::{sum_to_shape, unary, unary_backward, Binary, Unary};
use latentact::Tensor;
use latentact_reference::elementwise as reference;

const UNARY: &[(Unary, &str, f32, bool)] = &[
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
    (Unary::AddScalar(0.3), "add_scalar", 0.3, false),
    (Unary::MulScalar(-2.0), "mul_scalar", -2.0, false),
    (Unary::PowScalar(2.5), "pow_scalar", 2.5, true),
    (Unary::ClampMin(0.1), "clamp_min", 0.1, false),
    (Unary::ClampMax(0.1), "clamp_max", 0.1, false),
];

/// Keeps points away from kinks (|x| < 0.02 or |x - 0.1| < 0.02) where a
/// finite difference straddles a non-differentiable point.
fn smooth_points(n: usize, seed: u64, positive: bool) -> Vec<f32> {
    rand_vec(n, seed)
        .into_iter()
        .map(|v| if positive { v.abs() + 0.2 } else { v * 2.0 })
        .map(|v| {
            if v.abs() < 0.02 || (v - 0.1).abs() < 0.02 {
                v + 0.05
            } else {
                v
            }
        })
        .collect()
}

#[test]
fn reference_unary_derivatives_match_finite_differences() {
    for &(_, name, alpha, positive) in UNARY {
        for &x in &smooth_points(40, 3, positive) {
            let (x, a, h) = (x as f64, alpha as f64, 1e-6);
            let fd = (reference::apply_unary(name, x + h, a)
                - reference::apply_unary(name, x - h, a))
                / (2.0 * h);
            let an = reference::unary_derivative(name, x, a);
            assert!(
                (fd - an).abs() <= 1e-6 + 1e-6 * an.abs(),
                "{name} at {x}: analytic {an} vs finite difference {fd}"
            );
        }
    }
}

#[test]
fn device_unary_backward_matches_reference() {
    let ctx = ctx();
    for &n in &[1usize, 7, 300, 272] {
        for &(op, name, alpha, positive) in UNARY {
            let xs = smooth_points(n, n as u64, positive);
            let gy = rand_vec(n, 77);
            let x = Tensor::from_slice(&ctx, &xs, &[n]).unwrap();
            let y = unary(&x, op).unwrap();
            let g = Tensor::from_slice(&ctx, &gy, &[n]).unwrap();
            let got = unary_backward(&x, &y, &g, op).unwrap().to_vec().unwrap();
            assert_close(
                &format!("{name} backward n={n}"),
                &got,
                &reference::unary_backward(&xs, &gy, name, alpha),
                1e-5,
                1e-4,
            );
        }
    }
}

/// The tanh-GELU derivative split as f'(x) = s + 2 x s s' u', with
/// u = c (x + 0.044715 x^3), s = sigmoid(2u), s' = sigmoid(-2u): the two
/// terms' magnitudes |s| + |2 x s s' u'| in f64, the scale of the rounding
/// error a cancellation-free f32 evaluation may make.
fn gelu_derivative_terms(x: f64) -> f64 {
    let c = (2.0 / std::f64::consts::PI).sqrt();
    let u = c * (x + 0.044715 * x.powi(3));
    let du = c * (1.0 + 3.0 * 0.044715 * x * x);
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let (s, sn) = (sig(2.0 * u), sig(-2.0 * u));
    s + (2.0 * x * s * sn * du).abs()
}

/// At large negative x the tanh form's (1 + tanh u) and (1 - tanh^2 u) lose
/// their significant digits in f32 (tanh u is within a few ulps of -1): the
/// old kernel gave -8.1830e-5 at x = -4.3 where the exact value is
/// -8.2336e-5 (0.6% off), and 0 further out (e.g. at x = -8.46, exact
/// -3.36e-23). The device derivative must stay within 1e-4 of the terms'
/// magnitude (relative) across [-10, 10].
#[test]
fn device_gelu_backward_is_accurate_at_large_negative_x() {
    let ctx = ctx();
    let mut xs: Vec<f32> = (0..=2000).map(|i| -10.0 + i as f32 * 0.01).collect();
    xs.push(-4.30);
    let n = xs.len();
    let x = Tensor::from_slice(&ctx, &xs, &[n]).unwrap();
    let y = unary(&x, Unary::Gelu).unwrap();
    let g = Tensor::full(&ctx, 1.0, &[n]);
    let got = unary_backward(&x, &y, &g, Unary::Gelu)
        .unwrap()
        .to_vec()
        .unwrap();

    let at = got[n - 1] as f64;
    let want = reference::unary_derivative("gelu", -4.30f32 as f64, 0.0);
    // f64, both the tanh form and the sigmoid form, and central differences.
    assert!(
        (want - -8.2336e-5).abs() < 1e-9,
        "reference f'(-4.3) = {want:e}"
    );
    assert!(
        ((at - want) / want).abs() < 5e-3,
        "gelu backward at x = -4.3: got {at:e}, exact {want:e}"
    );

    let mut worst: Option<(f32, f64, f64, f64)> = None;
    for (&xv, &gv) in xs.iter().zip(&got) {
        let want = reference::unary_derivative("gelu", xv as f64, 0.0);
        let tol = 1e-4 * gelu_derivative_terms(xv as f64) + 1e-30;
        let excess = (gv as f64 - want).abs() / tol;
        if excess > 1.0 && worst.is_none_or(|w| excess > w.3) {
            worst = Some((xv, gv as f64, want, excess));
        }
    }
    if let Some((xv, gv, want, excess)) = worst {
        panic!(
            "gelu backward at x = {xv}: got {gv:e}, exact {want:e} ({excess:.1}x the tolerance)"
        );
    }
}

#[test]
fn sum_to_shape_matches_reference() {
    let ctx = ctx();
    let cases: &[(&[usize], &[usize])] = &[
        (&[3, 5], &[5]),
        (&[3, 5], &[3, 1]),
        (&[3, 5], &[1]),
        (&[4, 3, 6], &[3, 1]),
        (&[2, 3, 4, 5], &[1, 3, 1, 5]),
        (&[33, 17], &[17]),
        // Leading axes only with widths a multiple of 4 (sum_rows4), over
        // several workgroups of 8 lanes, and with kept axes of size 1.
        (&[7, 12], &[12]),
        (&[2, 3, 8], &[3, 8]),
        (&[5, 4, 8], &[1, 4, 8]),
        (&[6, 100], &[100]),
        (&[300, 64], &[64]),
        (&[4, 1, 8], &[1, 8]),
    ];
    for (k, &(full, small)) in cases.iter().enumerate() {
        let g = rand_vec(full.iter().product(), k as u64);
        let t = Tensor::from_slice(&ctx, &g, full).unwrap();
        let out = sum_to_shape(&t, small).unwrap();
        assert_eq!(out.shape(), small);
        assert_close(
            &format!("sum_to_shape {full:?}->{small:?}"),
            &out.to_vec().unwrap(),
            &reference::sum_to_shape(&g, full, small),
            1e-5,
            1e-5,
        );
    }
    let t = Tensor::zeros(&ctx, &[3, 5]);
    let err = sum_to_shape(&t, &[4]).unwrap_err().to_string();
    assert!(err.contains("[3, 5]") && err.contains("[4]"), "{err}");
}

/// f(a, b) = max((a * b + a) / b, a - b) with a [2, 3, 4] and b [3, 1], in f64.
fn composite_f64(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 0..2 {
        for j in 0..3 {
            for k in 0..4 {
                let (x, y) = (a[i * 12 + j * 4 + k], b[j]);
                out.push(((x * y + x) / y).max(x - y));
            }
        }
    }
    out
}

#[test]
fn tape_gradients_of_a_broadcast_expression_match_finite_differences() {
    let ctx = ctx();
    let a0: Vec<f32> = rand_vec(24, 5);
    let b0: Vec<f32> = rand_vec(3, 6)
        .iter()
        .map(|v| v.signum() * (v.abs() + 0.5))
        .collect();
    let seed: Vec<f32> = rand_vec(24, 8);
    let tape = Tape::new();
    let a = tape.leaf(Tensor::from_slice(&ctx, &a0, &[2, 3, 4]).unwrap());
    let b = tape.leaf(Tensor::from_slice(&ctx, &b0, &[3, 1]).unwrap());
    let ab = ag::mul(&a, &b).unwrap();
    let num = ag::add(&ab, &a).unwrap(); // a is used twice: gradients accumulate
    let q = ag::div(&num, &b).unwrap();
    let d = ag::sub(&a, &b).unwrap();
    let f = ag::binary(&q, &d, Binary::Max).unwrap();
    let grads = tape
        .backward_with(&f, Tensor::from_slice(&ctx, &seed, &[2, 3, 4]).unwrap())
        .unwrap();

    // Central differences of L = sum(seed * f) in f64.
    let loss = |a: &[f64], b: &[f64]| {
        composite_f64(a, b)
            .iter()
            .zip(&seed)
            .map(|(f, &s)| f * s as f64)
            .sum::<f64>()
    };
    let (a64, b64): (Vec<f64>, Vec<f64>) = (
        a0.iter().map(|&v| v as f64).collect(),
        b0.iter().map(|&v| v as f64).collect(),
    );
    let h = 1e-6;
    let fd = |which: usize, i: usize| {
        let (mut ap, mut am, mut bp, mut bm) = (a64.clone(), a64.clone(), b64.clone(), b64.clone());
        if which == 0 {
            ap[i] += h;
            am[i] -= h;
        } else {
            bp[i] += h;
            bm[i] -= h;
        }
        ((loss(&ap, &bp) - loss(&am, &bm)) / (2.0 * h)) as f32
    };
    let want_a: Vec<f32> = (0..24).map(|i| fd(0, i)).collect();
    let want_b: Vec<f32> = (0..3).map(|i| fd(1, i)).collect();
    assert_close(
        "dL/da",
        &grads.get(&a).unwrap().to_vec().unwrap(),
        &want_a,
        1e-4,
        1e-3,
    );
    assert_close(
        "dL/db",
        &grads.get(&b).unwrap().to_vec().unwrap(),
        &want_b,
        1e-4,
        1e-3,
    );
}

#[test]
fn no_grad_records_nothing_and_constants_get_no_gradient() {
    let ctx = ctx();
    let tape = Tape::new();
    let x = tape.leaf(Tensor::full(&ctx, 2.0, &[3]));
    let c = tape.constant(Tensor::full(&ctx, 5.0, &[3]));
    let before = tape.len();
    let y = tape.no_grad(|| ag::mul(&x, &c).unwrap());
    assert_eq!(tape.len(), before);
    assert!(!y.requires_grad());
    let z = ag::mul(&x, &c).unwrap();
    let grads = tape
        .backward_with(&z, Tensor::full(&ctx, 1.0, &[3]))
        .unwrap();
    assert_eq!(grads.get(&x).unwrap().to_vec().unwrap(), vec![5.0; 3]);
    assert!(grads.get(&c).is_none());
    let err = tape.backward(&z).unwrap_err().to_string();
    assert!(err.contains("one element") && err.contains("[3]"), "{err}");
}

/// The exact-GELU derivative Phi(x) + x phi(x) on the device against f64
/// (reference::normal_cdf from an independent erf) over x = -10..10: within
/// 2e-6 of the terms' magnitude |Phi| + |x phi| (relative), the scale of a
/// cancellation-free f32 evaluation's rounding (the derivative itself
/// crosses 0 near x = -0.75, where only an absolute bound makes sense).
#[test]
fn device_gelu_erf_backward_is_accurate_over_minus_ten_to_ten() {
    let ctx = ctx();
    let xs: Vec<f32> = (0..=2000).map(|i| -10.0 + i as f32 * 0.01).collect();
    let n = xs.len();
    let x = Tensor::from_slice(&ctx, &xs, &[n]).unwrap();
    let y = unary(&x, Unary::GeluErf).unwrap();
    let g = Tensor::full(&ctx, 1.0, &[n]);
    let got = unary_backward(&x, &y, &g, Unary::GeluErf)
        .unwrap()
        .to_vec()
        .unwrap();
    let mut worst = (0.0f32, 0.0f64);
    for (&xv, &gv) in xs.iter().zip(&got) {
        let x64 = xv as f64;
        let want = reference::unary_derivative("gelu_erf", x64, 0.0);
        let pdf = (-0.5 * x64 * x64).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let scale = reference::normal_cdf(x64) + (x64 * pdf).abs();
        let rel = (gv as f64 - want).abs() / (scale + 1e-30);
        if rel > worst.1 {
            worst = (xv, rel);
        }
    }
    eprintln!(
        "gelu_erf backward: worst error {:e} of the terms' magnitude at x = {}",
        worst.1, worst.0
    );
    assert!(
        worst.1 < 2e-6,
        "gelu_erf backward: error {:e} of the terms' magnitude at x = {}",
        worst.1,
        worst.0
    );
    // At x = -4.3: Phi(-4.3) - 4.3 phi(-4.3) = -1.5709e-4.
    let at = reference::unary_derivative("gelu_erf", -4.3, 0.0);
    assert!(
        (at - -1.570_9e-4).abs() < 1e-7,
        "reference f'(-4.3) = {at:e}"
    );
}
