//! Attention gradients: reference backward vs finite differences in f64, and
//! the device backward (recomputing P from lse) vs the reference, with and
//! without masks, at head dims that are not multiples of 4.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::{attention::attention_var, Tape};
use latentact::Tensor;
use latentact_reference::attention_backward::{backward, forward_f64};

#[test]
fn reference_backward_matches_finite_differences() {
    let (tq, tk, d, dv) = (3, 4, 5, 2);
    let scale = 0.7;
    let q = rand_vec(tq * d, 1);
    let k = rand_vec(tk * d, 2);
    let v = rand_vec(tk * dv, 3);
    let g = rand_vec(tq * dv, 4);
    let mask: Vec<f32> = (0..tq * tk)
        .map(|i| if i % 5 == 3 { -1e9 } else { (i as f32) * 0.1 })
        .collect();
    let (dq, dk, dvv) = backward(&q, &k, &v, Some(&mask), &g, tq, tk, d, dv, scale);
    let to64 = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
    let m64 = to64(&mask);
    let loss = |a: &[Vec<f64>; 3]| -> f64 {
        forward_f64(&a[0], &a[1], &a[2], Some(&m64), tq, tk, d, dv, scale)
            .iter()
            .zip(&g)
            .map(|(y, &g)| y * g as f64)
            .sum()
    };
    let base = [to64(&q), to64(&k), to64(&v)];
    for (which, analytic) in [&dq, &dk, &dvv].into_iter().enumerate() {
        for i in 0..base[which].len() {
            let mut up = base.clone();
            up[which][i] += 1e-6;
            let mut down = base.clone();
            down[which][i] -= 1e-6;
            let fd = (loss(&up) - loss(&down)) / 2e-6;
            assert!(
                (fd - analytic[i] as f64).abs() < 1e-6,
                "input {which} element {i}: {} vs {fd}",
                analytic[i]
            );
        }
    }
}

/// (lead, tq, tk, d, dv, mask shape: 0 none, 1 [tq,tk], 2 [lead0, tq, tk])
const CASES: &[(&[usize], usize, usize, usize, usize, u8)] = &[
    (&[1], 1, 1, 1, 1, 0),
    (&[2], 7, 5, 7, 3, 1),
    (&[3], 30, 30, 32, 32, 0),
    (&[2, 2], 33, 17, 64, 64, 2),
    (&[1], 8, 9, 128, 128, 1),
];

#[test]
fn device_backward_matches_reference() {
    let ctx = ctx();
    for &(lead, tq, tk, d, dv, mask_kind) in CASES {
        let bh: usize = lead.iter().product();
        let shape = |t: usize, w: usize| {
            let mut s = lead.to_vec();
            s.extend([t, w]);
            s
        };
        let q0 = rand_vec(bh * tq * d, 10);
        let k0 = rand_vec(bh * tk * d, 11);
        let v0 = rand_vec(bh * tk * dv, 12);
        let g0 = rand_vec(bh * tq * dv, 13);
        // Causal-style mask with a fully masked first row in the [lead0, ..] case.
        let mask_slices = match mask_kind {
            0 => 0,
            1 => 1,
            _ => lead[0],
        };
        let mask0: Vec<f32> = (0..mask_slices * tq * tk)
            .map(|e| {
                let (s, i, j) = (e / (tq * tk), (e / tk) % tq, e % tk);
                if j > i + s || (mask_kind == 2 && s == 0 && i == 0) {
                    f32::NEG_INFINITY
                } else {
                    0.0
                }
            })
            .collect();
        let mask = match mask_kind {
            0 => None,
            1 => Some(Tensor::from_slice(&ctx, &mask0, &[tq, tk]).unwrap()),
            _ => Some(Tensor::from_slice(&ctx, &mask0, &[lead[0], tq, tk]).unwrap()),
        };
        let tape = Tape::new();
        let q = tape.leaf(Tensor::from_slice(&ctx, &q0, &shape(tq, d)).unwrap());
        let k = tape.leaf(Tensor::from_slice(&ctx, &k0, &shape(tk, d)).unwrap());
        let v = tape.leaf(Tensor::from_slice(&ctx, &v0, &shape(tk, dv)).unwrap());
        let y = attention_var(&q, &k, &v, mask.as_ref(), None).unwrap();
        let grads = tape
            .backward_with(&y, Tensor::from_slice(&ctx, &g0, y.shape()).unwrap())
            .unwrap();
        let (gq, gk, gv) = (
            grads.get(&q).unwrap().to_vec().unwrap(),
            grads.get(&k).unwrap().to_vec().unwrap(),
            grads.get(&v).unwrap().to_vec().unwrap(),
        );
        let scale = 1.0 / (d as f64).sqrt();
        let per_mask = bh / mask_slices.max(1);
        for s in 0..bh {
            let m = (mask_slices > 0)
                .then(|| &mask0[(s / per_mask) * tq * tk..(s / per_mask + 1) * tq * tk]);
            let (dq, dk, dvv) = backward(
                &q0[s * tq * d..(s + 1) * tq * d],
                &k0[s * tk * d..(s + 1) * tk * d],
                &v0[s * tk * dv..(s + 1) * tk * dv],
                m,
                &g0[s * tq * dv..(s + 1) * tq * dv],
                tq,
                tk,
                d,
                dv,
                scale,
            );
            let what =
                format!("lead {lead:?} tq {tq} tk {tk} d {d} dv {dv} mask {mask_kind} slice {s}");
            assert_close(
                &format!("dq {what}"),
                &gq[s * tq * d..(s + 1) * tq * d],
                &dq,
                1e-5,
                1e-3,
            );
            assert_close(
                &format!("dk {what}"),
                &gk[s * tk * d..(s + 1) * tk * d],
                &dk,
                1e-5,
                1e-3,
            );
            assert_close(
                &format!("dv {what}"),
                &gv[s * tk * dv..(s + 1) * tk * dv],
                &dvv,
                1e-5,
                1e-3,
            );
        }
    }
}
