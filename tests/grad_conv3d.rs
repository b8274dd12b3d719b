//! conv3d gradients: the reference backward against central finite
//! differences of an f64 forward, then the device backward (every dx and dw
//! variant that applies, and the tape's default path) against the reference
//! backward, at the model's channel pairs and at awkward shapes (odd sizes,
//! 1..16 channels, kernels 1, 2, 3 and mixed, padding 0..3).

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::conv3d::{
    conv3d, conv3d_backward_input, conv3d_backward_input_with, conv3d_backward_weight,
    conv3d_backward_weight_with, relu_mask, InputGradVariant, WeightGradVariant,
};
use latentact::autograd::Tape;
use latentact::runtime::KernelVariant;
use latentact::Tensor;
use latentact_reference::conv3d_backward as reference;

/// dx: f32 sums of at most 16 * 27 products of values in [-1, 1].
const DX_ATOL: f32 = 1e-4;
const DX_RTOL: f32 = 1e-4;
/// dw and db: f32 sums over up to N*OD*OH*OW = 8192 products, reduced in
/// chunks; the bound grows with the reduction length (see `dw_atol`).
const DW_RTOL: f32 = 1e-4;

fn dw_atol(reduction_len: usize) -> f32 {
    1e-5 + 2e-7 * reduction_len as f32
}

fn out_shape(x: [usize; 5], w: [usize; 5], pad: usize) -> [usize; 5] {
    let o = |i: usize| x[i] + 2 * pad + 1 - w[i];
    [x[0], w[0], o(2), o(3), o(4)]
}

#[test]
fn reference_backward_matches_finite_differences() {
    // (x, w, padding, relu): a bias in every case.
    let cases = [
        ([2, 2, 3, 4, 3], [3, 2, 3, 2, 3], 1, true),
        ([1, 3, 3, 3, 4], [2, 3, 2, 2, 2], 0, false),
        ([1, 2, 2, 3, 3], [2, 2, 1, 1, 1], 1, true),
        ([1, 1, 2, 2, 5], [2, 1, 3, 3, 3], 2, false),
    ];
    for (k, &(xs, ws, pad, relu)) in cases.iter().enumerate() {
        let seed = 10 * k as u64;
        let x = rand_vec(xs.iter().product(), seed + 1);
        let w = rand_vec(ws.iter().product(), seed + 2);
        let b = rand_vec(ws[0], seed + 3);
        let ys = out_shape(xs, ws, pad);
        let dy = rand_vec(ys.iter().product(), seed + 4);
        let f64v = |v: &[f32]| v.iter().map(|&e| e as f64).collect::<Vec<f64>>();
        let (x64, w64, b64) = (f64v(&x), f64v(&w), f64v(&b));
        let pre = reference::conv3d_f64(&x64, xs, &w64, ws, Some(&b64), pad);
        if relu {
            // Finite differences are only valid away from the ReLU kink.
            let margin = pre.iter().fold(f64::INFINITY, |m, v| m.min(v.abs()));
            assert!(
                margin > 1e-4,
                "case {k}: a pre-activation is {margin} from 0"
            );
        }
        let act = |v: f64| if relu { v.max(0.0) } else { v };
        let y: Vec<f32> = pre.iter().map(|&v| act(v) as f32).collect();
        let g = if relu {
            reference::relu_mask(&dy, &y)
        } else {
            dy.clone()
        };
        let (dx, dw, db) = reference::conv3d_backward(&x, xs, &w, ws, &g, pad);
        let loss = |x: &[f64], w: &[f64], b: &[f64]| -> f64 {
            reference::conv3d_f64(x, xs, w, ws, Some(b), pad)
                .iter()
                .zip(&dy)
                .map(|(&v, &d)| act(v) * d as f64)
                .sum()
        };
        let h = 1e-6;
        let check = |what: &str, analytic: &[f32], at: &dyn Fn(usize, f64) -> f64| {
            for (i, &a) in analytic.iter().enumerate() {
                let fd = (at(i, h) - at(i, -h)) / (2.0 * h);
                assert!(
                    (fd - a as f64).abs() < 1e-5 * (1.0 + fd.abs()),
                    "case {k} {what}[{i}]: backward {a} vs finite difference {fd}"
                );
            }
        };
        let bump = |v: &[f64], i: usize, d: f64| {
            let mut v = v.to_vec();
            v[i] += d;
            v
        };
        check("dx", &dx, &|i, d| loss(&bump(&x64, i, d), &w64, &b64));
        check("dw", &dw, &|i, d| loss(&x64, &bump(&w64, i, d), &b64));
        check("db", &db, &|i, d| loss(&x64, &w64, &bump(&b64, i, d)));
    }
}

/// Device gradients of one convolution (every variant that applies) against
/// the reference backward.
fn check_device(xs: [usize; 5], ws: [usize; 5], pad: usize, seed: u64) {
    let ctx = ctx();
    let ys = out_shape(xs, ws, pad);
    let x = rand_vec(xs.iter().product(), seed);
    let w = rand_vec(ws.iter().product(), seed + 1);
    let dy = rand_vec(ys.iter().product(), seed + 2);
    let (want_dx, want_dw, want_db) = reference::conv3d_backward(&x, xs, &w, ws, &dy, pad);
    let tx = Tensor::from_slice(&ctx, &x, &xs).unwrap();
    let tw = Tensor::from_slice(&ctx, &w, &ws).unwrap();
    let tdy = Tensor::from_slice(&ctx, &dy, &ys).unwrap();
    let what = format!("x {xs:?} w {ws:?} pad {pad}");
    for &variant in InputGradVariant::all() {
        if !variant.supports(xs[4], ys[4], [ws[2], ws[3], ws[4]], pad) {
            continue;
        }
        let dx = conv3d_backward_input_with(&tdy, &tw, &xs, pad, Some(variant)).unwrap();
        assert_eq!(dx.shape(), &xs[..]);
        assert_close(
            &format!("dx {variant:?} {what}"),
            &dx.to_vec().unwrap(),
            &want_dx,
            DX_ATOL,
            DX_RTOL,
        );
    }
    let atol = dw_atol(ys[0] * ys[2] * ys[3] * ys[4]);
    for &variant in WeightGradVariant::all() {
        if !variant.supports(xs[4], ys[4], ws[3], ws[4]) {
            continue;
        }
        let (dw, db) = conv3d_backward_weight_with(&tx, &tdy, &ws, pad, Some(variant)).unwrap();
        assert_eq!(dw.shape(), &ws[..]);
        assert_eq!(db.shape(), &[ws[0]]);
        let dw_what = format!("dw {variant:?} {what}");
        assert_close(&dw_what, &dw.to_vec().unwrap(), &want_dw, atol, DW_RTOL);
        let db_what = format!("db {variant:?} {what}");
        assert_close(&db_what, &db.to_vec().unwrap(), &want_db, atol, DW_RTOL);
    }
}

#[test]
fn model_channel_pairs_kernel3_pad1() {
    let cases = [
        (1, 1, 4, 16),
        (2, 3, 4, 8),
        (2, 4, 8, 8),
        (1, 8, 8, 4),
        (2, 8, 16, 2),
        (2, 16, 16, 1),
    ];
    for (k, &(n, cin, cout, s)) in cases.iter().enumerate() {
        check_device([n, cin, s, s, s], [cout, cin, 3, 3, 3], 1, 10 + k as u64);
    }
}

#[test]
fn awkward_shapes_channels_kernels_and_padding() {
    let cases = [
        ([1, 3, 5, 6, 7], [5, 3, 3, 3, 3], 1),
        ([2, 1, 7, 5, 6], [1, 1, 3, 3, 3], 1),
        ([1, 2, 3, 3, 3], [7, 2, 3, 3, 3], 0),
        ([2, 5, 1, 3, 9], [3, 5, 3, 3, 3], 1),
        ([1, 1, 1, 1, 1], [1, 1, 3, 3, 3], 1),
        ([1, 2, 3, 4, 5], [6, 2, 3, 3, 3], 2),
        ([1, 4, 5, 6, 7], [8, 4, 1, 1, 1], 1),
        ([2, 2, 5, 6, 7], [3, 2, 2, 2, 2], 0),
        ([1, 2, 5, 6, 7], [3, 2, 3, 2, 1], 1),
        ([1, 1, 6, 6, 17], [2, 1, 1, 3, 5], 2),
        ([1, 2, 4, 4, 4], [2, 2, 4, 4, 4], 0),
        ([3, 3, 7, 7, 7], [5, 3, 3, 3, 3], 1),
        ([3, 8, 2, 2, 2], [16, 8, 3, 3, 3], 1),
        ([3, 16, 1, 1, 1], [16, 16, 3, 3, 3], 1),
        ([2, 4, 5, 5, 5], [8, 4, 3, 3, 3], 1),
    ];
    for (k, &(xs, ws, pad)) in cases.iter().enumerate() {
        check_device(xs, ws, pad, 100 + k as u64);
    }
}

#[test]
fn rows3x3_variants_at_aligned_widths() {
    // W and OW multiples of 4: odd padding with a 3x3 in-plane kernel; any KD.
    // The dx row kernels take padding 1 only (padding 3 runs X4C4 / X16C1);
    // odd heights leave a partial block of rows.
    let cases = [
        ([2, 1, 4, 5, 8], [4, 1, 3, 3, 3], 1),
        ([1, 3, 3, 2, 12], [5, 3, 3, 3, 3], 1),
        ([1, 2, 2, 3, 8], [6, 2, 2, 3, 3], 1),
        ([1, 1, 3, 3, 4], [1, 1, 1, 3, 3], 3),
        ([3, 2, 5, 7, 4], [9, 2, 3, 3, 3], 1),
        ([1, 5, 3, 6, 8], [3, 5, 3, 3, 3], 1),
        ([2, 9, 2, 3, 4], [2, 9, 2, 3, 3], 1),
    ];
    for (k, &(xs, ws, pad)) in cases.iter().enumerate() {
        let ys = out_shape(xs, ws, pad);
        assert!(WeightGradVariant::Rows3x3.supports(xs[4], ys[4], ws[3], ws[4]));
        let dx_rows =
            InputGradVariant::Rows3x3C4.supports(xs[4], ys[4], [ws[2], ws[3], ws[4]], pad);
        assert_eq!(dx_rows, pad == 1);
        check_device(xs, ws, pad, 200 + k as u64);
    }
}

#[test]
fn tape_gradients_with_bias_and_relu() {
    let ctx = ctx();
    let cases = [
        ([2, 1, 8, 8, 8], [4, 1, 3, 3, 3], 1),
        ([1, 3, 5, 6, 7], [5, 3, 3, 3, 3], 1),
        ([2, 4, 3, 4, 5], [2, 4, 2, 3, 1], 0),
    ];
    for (k, &(xs, ws, pad)) in cases.iter().enumerate() {
        let seed = 300 + 10 * k as u64;
        let x = rand_vec(xs.iter().product(), seed);
        let w = rand_vec(ws.iter().product(), seed + 1);
        let b = rand_vec(ws[0], seed + 2);
        let ys = out_shape(xs, ws, pad);
        let dy = rand_vec(ys.iter().product(), seed + 3);
        let (y_ref, _) = latentact_reference::conv3d::conv3d(&x, xs, &w, ws, Some(&b), pad, true);
        let g = reference::relu_mask(&dy, &y_ref);
        let (want_dx, want_dw, want_db) = reference::conv3d_backward(&x, xs, &w, ws, &g, pad);

        let tape = Tape::new();
        let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &xs).unwrap());
        let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &ws).unwrap());
        let bv = tape.leaf(Tensor::from_slice(&ctx, &b, &[ws[0]]).unwrap());
        let y = conv3d(&xv, &wv, Some(&bv), pad, true).unwrap();
        assert_eq!(y.shape(), &ys[..]);
        let grads = tape
            .backward_with(&y, Tensor::from_slice(&ctx, &dy, &ys).unwrap())
            .unwrap();
        let what = format!("tape x {xs:?} w {ws:?} pad {pad}");
        let atol = dw_atol(ys[0] * ys[2] * ys[3] * ys[4]);
        let got = |v| grads.get(v).unwrap().to_vec().unwrap();
        assert_close(&format!("dx {what}"), &got(&xv), &want_dx, DX_ATOL, DX_RTOL);
        assert_close(&format!("dw {what}"), &got(&wv), &want_dw, atol, DW_RTOL);
        assert_close(&format!("db {what}"), &got(&bv), &want_db, atol, DW_RTOL);
    }
}

#[test]
fn tape_skips_gradients_nobody_needs() {
    // A constant input (the contact heatmaps) gets no dx; a constant weight
    // no dw; without a bias, two gradients.
    let ctx = ctx();
    let (xs, ws) = ([1, 2, 4, 4, 4], [3, 2, 3, 3, 3]);
    let x = rand_vec(128, 1);
    let w = rand_vec(162, 2);
    let tape = Tape::new();
    let xc = tape.constant(Tensor::from_slice(&ctx, &x, &xs).unwrap());
    let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &ws).unwrap());
    let y = conv3d(&xc, &wv, None, 1, false).unwrap();
    let dy = rand_vec(3 * 64, 3);
    let grads = tape
        .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[1, 3, 4, 4, 4]).unwrap())
        .unwrap();
    assert!(grads.get(&xc).is_none());
    let (_, want_dw, _) = reference::conv3d_backward(&x, xs, &w, ws, &dy, 1);
    assert_close(
        "dw with constant x",
        &grads.get(&wv).unwrap().to_vec().unwrap(),
        &want_dw,
        dw_atol(64),
        DW_RTOL,
    );

    let tape = Tape::new();
    let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &xs).unwrap());
    let wc = tape.constant(Tensor::from_slice(&ctx, &w, &ws).unwrap());
    let y = conv3d(&xv, &wc, None, 1, false).unwrap();
    let grads = tape
        .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[1, 3, 4, 4, 4]).unwrap())
        .unwrap();
    assert!(grads.get(&wc).is_none());
    let (want_dx, _, _) = reference::conv3d_backward(&x, xs, &w, ws, &dy, 1);
    assert_close(
        "dx with constant w",
        &grads.get(&xv).unwrap().to_vec().unwrap(),
        &want_dx,
        DX_ATOL,
        DX_RTOL,
    );
}

#[test]
fn relu_mask_matches_reference_for_both_entry_points() {
    let ctx = ctx();
    for n in [7usize, 64, 1001] {
        let y: Vec<f32> = rand_vec(n, n as u64).iter().map(|v| v.max(0.0)).collect();
        let dy = rand_vec(n, 1 + n as u64);
        let got = relu_mask(
            &Tensor::from_slice(&ctx, &dy, &[n]).unwrap(),
            &Tensor::from_slice(&ctx, &y, &[n]).unwrap(),
        )
        .unwrap();
        assert_eq!(
            got.to_vec().unwrap(),
            reference::relu_mask(&dy, &y),
            "n {n}"
        );
    }
}

#[test]
fn weight_gradient_is_deterministic() {
    // Many chunks and several sum passes: the same bits on every call.
    let ctx = ctx();
    let (xs, ws) = ([6, 2, 8, 8, 8], [4, 2, 3, 3, 3]);
    let tx = Tensor::from_slice(&ctx, &rand_vec(6 * 2 * 512, 5), &xs).unwrap();
    let tdy = Tensor::from_slice(&ctx, &rand_vec(6 * 4 * 512, 6), &[6, 4, 8, 8, 8]).unwrap();
    for &variant in WeightGradVariant::all() {
        let run = || {
            let (dw, db) = conv3d_backward_weight_with(&tx, &tdy, &ws, 1, Some(variant)).unwrap();
            (dw.to_vec().unwrap(), db.to_vec().unwrap())
        };
        let first = run();
        for _ in 0..2 {
            let again = run();
            let same =
                |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(
                same(&first.0, &again.0) && same(&first.1, &again.1),
                "{variant:?}"
            );
        }
    }
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[1, 2, 4, 4, 4]);
    let w = Tensor::zeros(&ctx, &[3, 2, 3, 3, 3]);
    let dy_bad = Tensor::zeros(&ctx, &[1, 3, 4, 4, 5]);
    let err = conv3d_backward_input(&dy_bad, &w, &[1, 2, 4, 4, 4], 1)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("dy [1, 3, 4, 4, 5]") && err.contains("[1, 3, 4, 4, 4]"),
        "{err}"
    );
    let err = conv3d_backward_weight(&x, &dy_bad, &[3, 2, 3, 3, 3], 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("dy [1, 3, 4, 4, 5]"), "{err}");
    let err = conv3d_backward_weight(&x, &dy_bad, &[3, 5, 3, 3, 3], 1)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("channels") && err.contains("[3, 5, 3, 3, 3]"),
        "{err}"
    );

    // Rows3x3 needs widths multiple of 4 and a 3x3 in-plane kernel.
    let x6 = Tensor::zeros(&ctx, &[1, 2, 4, 4, 6]);
    let dy6 = Tensor::zeros(&ctx, &[1, 3, 4, 4, 6]);
    let err = conv3d_backward_weight_with(
        &x6,
        &dy6,
        &[3, 2, 3, 3, 3],
        1,
        Some(WeightGradVariant::Rows3x3),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("Rows3x3") && err.contains("[1, 2, 4, 4, 6]"),
        "{err}"
    );

    let err = conv3d_backward_input_with(
        &dy6,
        &w,
        &[1, 2, 4, 4, 6],
        1,
        Some(InputGradVariant::Rows3x3C1),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("Rows3x3C1") && err.contains("[1, 2, 4, 4, 6]"),
        "{err}"
    );

    let y = Tensor::zeros(&ctx, &[2, 3]);
    let err = relu_mask(&Tensor::zeros(&ctx, &[3, 2]), &y)
        .unwrap_err()
        .to_string();
    assert!(err.contains("[3, 2]") && err.contains("[2, 3]"), "{err}");
}

/// The strided backward: the reference against finite differences of the
/// strided f64 forward, then the device (tape: dx_strided and dw_general)
/// against the reference, at odd sizes, stride 2 and 3 (and mixed), padding 0..2.
#[test]
fn strided_gradients_match_reference_and_finite_differences() {
    use latentact::autograd::conv3d::conv3d_strided;
    let ctx = ctx();
    let cases: [StridedCase; 5] = [
        ([1, 2, 7, 7, 7], [3, 2, 3, 3, 3], 1, [2, 2, 2]),
        ([2, 1, 5, 6, 7], [2, 1, 3, 3, 3], 0, [2, 2, 2]),
        ([1, 2, 9, 8, 10], [2, 2, 3, 2, 3], 2, [3, 3, 3]),
        ([1, 3, 5, 7, 9], [4, 3, 2, 3, 3], 1, [1, 2, 3]),
        ([1, 1, 6, 6, 6], [1, 1, 1, 2, 1], 0, [3, 2, 2]),
    ];
    for (k, &(xs, ws, pad, stride)) in cases.iter().enumerate() {
        let seed = 700 + 10 * k as u64;
        let x = rand_vec(xs.iter().product(), seed);
        let w = rand_vec(ws.iter().product(), seed + 1);
        let b = rand_vec(ws[0], seed + 2);
        let (_, ys) =
            latentact_reference::conv3d::conv3d_strided(&x, xs, &w, ws, None, pad, stride, false);
        let dy = rand_vec(ys.iter().product(), seed + 3);
        let (want_dx, want_dw, want_db) =
            reference::conv3d_backward_strided(&x, xs, &w, ws, &dy, pad, stride);

        // The reference: central differences of sum(dy * conv(x, w)).
        let f64v = |v: &[f32]| v.iter().map(|&e| e as f64).collect::<Vec<f64>>();
        let (x64, w64, dy64) = (f64v(&x), f64v(&w), f64v(&dy));
        let loss = |x: &[f64], w: &[f64]| -> f64 {
            reference::conv3d_f64_strided(x, xs, w, ws, None, pad, stride)
                .iter()
                .zip(&dy64)
                .map(|(a, b)| a * b)
                .sum()
        };
        let h = 1e-4;
        for i in (0..x64.len()).step_by(7) {
            let (mut p, mut m) = (x64.clone(), x64.clone());
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&p, &w64) - loss(&m, &w64)) / (2.0 * h);
            assert!(
                (fd - want_dx[i] as f64).abs() < 1e-4,
                "case {k} dx[{i}]: fd {fd}, ref {}",
                want_dx[i]
            );
        }
        for i in (0..w64.len()).step_by(5) {
            let (mut p, mut m) = (w64.clone(), w64.clone());
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&x64, &p) - loss(&x64, &m)) / (2.0 * h);
            assert!(
                (fd - want_dw[i] as f64).abs() < 1e-4,
                "case {k} dw[{i}]: fd {fd}, ref {}",
                want_dw[i]
            );
        }

        let tape = Tape::new();
        let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &xs).unwrap());
        let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &ws).unwrap());
        let bv = tape.leaf(Tensor::from_slice(&ctx, &b, &[ws[0]]).unwrap());
        let y = conv3d_strided(&xv, &wv, Some(&bv), pad, stride, false).unwrap();
        assert_eq!(y.shape(), &ys[..]);
        let grads = tape
            .backward_with(&y, Tensor::from_slice(&ctx, &dy, &ys).unwrap())
            .unwrap();
        let what = format!("x {xs:?} w {ws:?} pad {pad} stride {stride:?}");
        let atol = dw_atol(ys[0] * ys[2] * ys[3] * ys[4]);
        let got = |v| grads.get(v).unwrap().to_vec().unwrap();
        assert_close(&format!("dx {what}"), &got(&xv), &want_dx, DX_ATOL, DX_RTOL);
        assert_close(&format!("dw {what}"), &got(&wv), &want_dw, atol, DW_RTOL);
        assert_close(&format!("db {what}"), &got(&bv), &want_db, atol, DW_RTOL);
    }
}

/// (x shape, weight shape, padding, stride).
type StridedCase = ([usize; 5], [usize; 5], usize, [usize; 3]);
