//! maxpool3d gradients: the reference backward against finite differences,
//! the device backward against the reference on odd and even volumes (both
//! kernel variants), ties, a conv3d -> ReLU -> maxpool3d block on the tape
//! (as two nodes and as the fused conv3d_relu_maxpool node), and error cases. The backward only moves values, so device and reference
//! agree exactly.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::conv3d::{
    conv3d, conv3d_relu_maxpool, maxpool3d, maxpool3d_backward, maxpool3d_backward_relu,
};
use latentact::autograd::Tape;
use latentact::{DType, Tensor};
use latentact_reference::{
    conv3d as conv_ref, conv3d_backward as conv_grad_ref, maxpool3d as pool_ref,
    maxpool3d_backward as reference,
};

/// Shapes with odd sizes (uncovered last rows/columns/planes), widths
/// multiple of 4 (the vec4 kernel) and not, many planes.
const SHAPES: [[usize; 5]; 10] = [
    [1, 1, 2, 2, 2],
    [2, 3, 3, 3, 3],
    [1, 2, 5, 6, 7],
    [2, 4, 16, 16, 16],
    [1, 1, 2, 9, 4],
    [3, 2, 7, 2, 5],
    [1, 17, 4, 4, 3],
    [2, 3, 5, 3, 8],
    [1, 2, 3, 7, 12],
    [1, 1, 3, 5, 9],
];

fn pooled(s: [usize; 5]) -> [usize; 5] {
    [s[0], s[1], s[2] / 2, s[3] / 2, s[4] / 2]
}

#[test]
fn reference_backward_matches_finite_differences() {
    for (k, &shape) in [[1usize, 2, 3, 4, 5], [2, 1, 2, 2, 2]].iter().enumerate() {
        let x = rand_vec(shape.iter().product(), 70 + k as u64);
        let (_, idx, out) = pool_ref::maxpool3d(&x, shape);
        let dy = rand_vec(out.iter().product(), 80 + k as u64);
        let dx = reference::maxpool3d_backward(&dy, &idx, shape);
        let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
        let loss = |x: &[f64]| -> f64 {
            reference::maxpool3d_f64(x, shape)
                .iter()
                .zip(&dy)
                .map(|(v, &g)| v * g as f64)
                .sum()
        };
        let h = 1e-7; // far below the gaps between random values
        for i in 0..x.len() {
            let (mut p, mut m) = (x64.clone(), x64.clone());
            p[i] += h;
            m[i] -= h;
            let fd = (loss(&p) - loss(&m)) / (2.0 * h);
            assert!(
                (fd - dx[i] as f64).abs() < 1e-6,
                "{shape:?} dx[{i}]: backward {} vs finite difference {fd}",
                dx[i]
            );
        }
    }
}

#[test]
fn device_backward_matches_reference() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        let x = rand_vec(shape.iter().product(), 40 + k as u64);
        let (_, idx, out) = pool_ref::maxpool3d(&x, shape);
        let dy = rand_vec(out.iter().product(), 90 + k as u64);
        let tape = Tape::new();
        let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &shape).unwrap());
        let y = maxpool3d(&xv).unwrap();
        assert_eq!(y.shape(), &pooled(shape)[..]);
        let grads = tape
            .backward_with(&y, Tensor::from_slice(&ctx, &dy, &out).unwrap())
            .unwrap();
        assert_eq!(
            grads.get(&xv).unwrap().to_vec().unwrap(),
            reference::maxpool3d_backward(&dy, &idx, shape),
            "{shape:?}"
        );
    }
}

#[test]
fn ties_send_the_gradient_to_the_first_maximum_only() {
    let ctx = ctx();
    for (k, &shape) in SHAPES.iter().enumerate() {
        // Five levels only: most windows hold a tie for their maximum.
        let x: Vec<f32> = rand_vec(shape.iter().product(), 500 + k as u64)
            .iter()
            .map(|v| (v * 2.0).round() / 2.0)
            .collect();
        let (_, idx, out) = pool_ref::maxpool3d(&x, shape);
        let dy: Vec<f32> = rand_vec(out.iter().product(), 600 + k as u64)
            .iter()
            .map(|v| v + 2.0) // nonzero, so a lost or doubled gradient shows
            .collect();
        let dx = maxpool3d_backward(
            &Tensor::from_slice(&ctx, &dy, &out).unwrap(),
            &Tensor::from_u32(&ctx, &idx, &out).unwrap(),
            &shape,
        )
        .unwrap()
        .to_vec()
        .unwrap();
        assert_eq!(
            dx,
            reference::maxpool3d_backward(&dy, &idx, shape),
            "{shape:?}"
        );
        // One nonzero per window, carrying its output's gradient.
        assert_eq!(
            dx.iter().filter(|&&v| v != 0.0).count(),
            dy.len(),
            "{shape:?}"
        );
    }
    // A constant volume: every window's first element takes the gradient.
    let shape = [1, 1, 4, 4, 4];
    let tape = Tape::new();
    let xv = tape.leaf(Tensor::full(&ctx, 3.0, &shape));
    let y = maxpool3d(&xv).unwrap();
    let grads = tape
        .backward_with(&y, Tensor::full(&ctx, 1.0, &[1, 1, 2, 2, 2]))
        .unwrap();
    let dx = grads.get(&xv).unwrap().to_vec().unwrap();
    for (i, &v) in dx.iter().enumerate() {
        let (x, y, z) = (i % 4, (i / 4) % 4, i / 16);
        let first = x % 2 == 0 && y % 2 == 0 && z % 2 == 0;
        assert_eq!(v, if first { 1.0 } else { 0.0 }, "dx[{i}]");
    }
}

#[test]
fn conv_relu_pool_block_on_the_tape() {
    // One stage of the contact module: Conv3d(1 -> 4, k3, p1) + ReLU + MaxPool2.
    let ctx = ctx();
    let (xs, ws) = ([2, 1, 8, 8, 8], [4, 1, 3, 3, 3]);
    let x = rand_vec(1024, 1);
    let w = rand_vec(108, 2);
    let b = rand_vec(4, 3);
    let (y, ys) = conv_ref::conv3d(&x, xs, &w, ws, Some(&b), 1, true);
    let (_, idx, ps) = pool_ref::maxpool3d(&y, ys);
    let dp = rand_vec(ps.iter().product(), 4);
    let dy = reference::maxpool3d_backward(&dp, &idx, ys);
    let g = conv_grad_ref::relu_mask(&dy, &y);
    let (want_dx, want_dw, want_db) = conv_grad_ref::conv3d_backward(&x, xs, &w, ws, &g, 1);

    let tape = Tape::new();
    let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &xs).unwrap());
    let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &ws).unwrap());
    let bv = tape.leaf(Tensor::from_slice(&ctx, &b, &[4]).unwrap());
    let pooled_v = maxpool3d(&conv3d(&xv, &wv, Some(&bv), 1, true).unwrap()).unwrap();
    let grads = tape
        .backward_with(&pooled_v, Tensor::from_slice(&ctx, &dp, &ps).unwrap())
        .unwrap();
    let got = |v| grads.get(v).unwrap().to_vec().unwrap();
    // A maximum that differs in the last bit between device and reference
    // would move a gradient: none of these values are that close.
    assert_close("block dx", &got(&xv), &want_dx, 1e-4, 1e-4);
    assert_close("block dw", &got(&wv), &want_dw, 1e-3, 1e-4);
    assert_close("block db", &got(&bv), &want_db, 1e-3, 1e-4);
}

#[test]
fn masked_backward_matches_reference_relu_mask() {
    // maxpool3d_backward_relu on the pool of a ReLU output (zeros where the
    // ReLU was off, including whole windows) against the reference pool
    // backward then the reference ReLU mask: both variants (W % 4 or not), odd sizes.
    let ctx = ctx();
    // Whether the mask changed any case (all-zero windows exist).
    let mut masked_some = false;
    for (k, &s) in SHAPES.iter().enumerate() {
        let y: Vec<f32> = rand_vec(s.iter().product(), 500 + k as u64)
            .into_iter()
            .map(|v| v.max(0.0))
            .collect();
        let (values, idx, ps) = pool_ref::maxpool3d(&y, s);
        let dp = rand_vec(ps.iter().product(), 600 + k as u64);
        let want = conv_grad_ref::relu_mask(&reference::maxpool3d_backward(&dp, &idx, s), &y);
        masked_some |= want != reference::maxpool3d_backward(&dp, &idx, s);
        let ty = Tensor::from_slice(&ctx, &y, &s).unwrap();
        let out = latentact::ops::maxpool3d::maxpool3d(&ty).unwrap();
        assert_eq!(out.values.to_vec().unwrap(), values, "pooled values {s:?}");
        let tdp = Tensor::from_slice(&ctx, &dp, &ps).unwrap();
        let got = maxpool3d_backward_relu(&tdp, &out.indices, &out.values, &s).unwrap();
        assert_eq!(got.to_vec().unwrap(), want, "masked pool backward {s:?}");
    }
    assert!(masked_some, "no case had a window the ReLU turned off");
}

#[test]
fn fused_conv_relu_pool_node_matches_two_nodes_bitwise() {
    // conv3d_relu_maxpool against maxpool3d(conv3d(.., relu)) on the tape:
    // the same pooled values and the same dx, dw, db bits (only where the
    // ReLU mask is applied moves), and the reference within tolerance. Widths
    // multiple of 4 and not, odd sizes, padding 0 and 1.
    let ctx = ctx();
    let cases = [
        ([2, 1, 8, 8, 8], [4, 1, 3, 3, 3], 1),
        ([1, 3, 5, 6, 7], [5, 3, 3, 3, 3], 1),
        ([2, 2, 4, 5, 8], [3, 2, 3, 3, 3], 1),
        ([1, 2, 6, 7, 6], [2, 2, 3, 2, 3], 0),
    ];
    for (k, &(xs, ws, pad)) in cases.iter().enumerate() {
        let seed = 700 + 10 * k as u64;
        let x = rand_vec(xs.iter().product(), seed);
        let w = rand_vec(ws.iter().product(), seed + 1);
        let b = rand_vec(ws[0], seed + 2);
        let (y, ys) = conv_ref::conv3d(&x, xs, &w, ws, Some(&b), pad, true);
        let (_, idx, ps) = pool_ref::maxpool3d(&y, ys);
        let dp = rand_vec(ps.iter().product(), seed + 3);
        let g = conv_grad_ref::relu_mask(&reference::maxpool3d_backward(&dp, &idx, ys), &y);
        let (want_dx, want_dw, want_db) = conv_grad_ref::conv3d_backward(&x, xs, &w, ws, &g, pad);

        let run = |fused: bool| {
            let tape = Tape::new();
            let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &xs).unwrap());
            let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &ws).unwrap());
            let bv = tape.leaf(Tensor::from_slice(&ctx, &b, &[ws[0]]).unwrap());
            let out = if fused {
                conv3d_relu_maxpool(&xv, &wv, Some(&bv), pad).unwrap()
            } else {
                maxpool3d(&conv3d(&xv, &wv, Some(&bv), pad, true).unwrap()).unwrap()
            };
            assert_eq!(out.shape(), &ps[..]);
            let grads = tape
                .backward_with(&out, Tensor::from_slice(&ctx, &dp, &ps).unwrap())
                .unwrap();
            let got = |v| grads.get(v).unwrap().to_vec().unwrap();
            let vals = out.value.to_vec().unwrap();
            (vals, got(&xv), got(&wv), got(&bv))
        };
        let two = run(false);
        let one = run(true);
        let what = format!("x {xs:?} w {ws:?} pad {pad}");
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one.0), bits(&two.0), "pooled values {what}");
        assert_eq!(bits(&one.1), bits(&two.1), "dx {what}");
        assert_eq!(bits(&one.2), bits(&two.2), "dw {what}");
        assert_eq!(bits(&one.3), bits(&two.3), "db {what}");
        assert_close(&format!("fused dx {what}"), &one.1, &want_dx, 1e-4, 1e-4);
        assert_close(&format!("fused dw {what}"), &one.2, &want_dw, 1e-3, 1e-4);
        assert_close(&format!("fused db {what}"), &one.3, &want_db, 1e-3, 1e-4);
    }
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let dy = Tensor::zeros(&ctx, &[1, 2, 2, 2, 3]);
    let idx = Tensor::empty(&ctx, &[1, 2, 2, 2, 2], DType::U32);
    let err = maxpool3d_backward(&dy, &idx, &[1, 2, 4, 4, 4])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("dy [1, 2, 2, 2, 3]") && err.contains("[1, 2, 2, 2, 2]"),
        "{err}"
    );
    let dy = Tensor::zeros(&ctx, &[1, 2, 2, 2, 2]);
    let idx_f32 = Tensor::zeros(&ctx, &[1, 2, 2, 2, 2]);
    let err = maxpool3d_backward(&dy, &idx_f32, &[1, 2, 4, 4, 4])
        .unwrap_err()
        .to_string();
    assert!(err.contains("indices") && err.contains("U32"), "{err}");
    let err = maxpool3d_backward(&dy, &idx, &[1, 2, 4, 4])
        .unwrap_err()
        .to_string();
    assert!(err.contains("[N, C, D, H, W]"), "{err}");
}
