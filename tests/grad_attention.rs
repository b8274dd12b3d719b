//! Attention gradients: reference backward vs finite differences in f64, and
//! the device backward (recomputing P from lse) vs the reference through the
//! tape and with every variant forced, with and without masks of each
//! shape (including fully masked rows), at head dims up to 512 and ones
//! that are not multiples of 4, launches split by slices, and error cases.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::attention::{
    attention_backward, attention_backward_with, attention_var, BackwardConfig, BackwardVariant,
};
use latentact::autograd::Tape;
use latentact::ops::attention::attention;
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

// Gradients are sums of up to 512-term f32 products of O(1) values.
const ATOL: f32 = 1e-5;
const RTOL: f32 = 1e-3;

/// (lead, tq, tk, d, dv, mask shape: 0 none, 1 [tq, tk], 2 [lead0, tq, tk],
/// 3 [lead0, 1, tq, tk])
type Case = (&'static [usize], usize, usize, usize, usize, u8);

/// Every variant runs these; the default one also the `DEFAULT_ONLY` ones.
const CASES: &[Case] = &[
    (&[1], 1, 1, 1, 1, 0),
    (&[2], 7, 5, 7, 3, 1),
    (&[2, 2], 33, 17, 64, 64, 2),
    (&[2], 9, 17, 512, 512, 1),
    (&[2], 5, 12, 200, 256, 2),
];

const DEFAULT_ONLY: &[Case] = &[
    (&[3], 30, 30, 32, 32, 0),
    (&[1], 8, 9, 128, 128, 1),
    (&[1], 6, 3, 256, 200, 0),
    (&[1], 4, 5, 509, 130, 1),
    (&[2, 3], 5, 7, 8, 8, 3),
];

struct Data {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    g: Vec<f32>,
    mask: Vec<f32>,
    /// Slices of `mask` (0: none).
    mask_slices: usize,
    mask_shape: Vec<usize>,
}

fn data(&(lead, tq, tk, d, dv, mask_kind): &Case) -> Data {
    let bh: usize = lead.iter().product();
    // Causal-style masks; the per-slice ones fully mask row 0 of slice 0.
    let (mask_slices, mask_shape) = match mask_kind {
        0 => (0, vec![]),
        1 => (1, vec![tq, tk]),
        2 => (lead[0], vec![lead[0], tq, tk]),
        _ => (lead[0], vec![lead[0], 1, tq, tk]),
    };
    let mask = (0..mask_slices * tq * tk)
        .map(|e| {
            let (s, i, j) = (e / (tq * tk), (e / tk) % tq, e % tk);
            if j > i + s || (mask_kind >= 2 && s == 0 && i == 0) {
                f32::NEG_INFINITY
            } else {
                0.0
            }
        })
        .collect();
    Data {
        q: rand_vec(bh * tq * d, 10),
        k: rand_vec(bh * tk * d, 11),
        v: rand_vec(bh * tk * dv, 12),
        g: rand_vec(bh * tq * dv, 13),
        mask,
        mask_slices,
        mask_shape,
    }
}

/// Compares device gradients (dq, dk, dv flattened over all slices) with
/// the reference, slice by slice.
fn check_against_reference(case: &Case, x: &Data, got: [&[f32]; 3], what: &str) {
    let &(lead, tq, tk, d, dv, mask_kind) = case;
    let bh: usize = lead.iter().product();
    let scale = 1.0 / (d as f64).sqrt();
    let per_mask = bh / x.mask_slices.max(1);
    for s in 0..bh {
        let m = (x.mask_slices > 0)
            .then(|| &x.mask[(s / per_mask) * tq * tk..(s / per_mask + 1) * tq * tk]);
        let (dq, dk, dvv) = backward(
            &x.q[s * tq * d..(s + 1) * tq * d],
            &x.k[s * tk * d..(s + 1) * tk * d],
            &x.v[s * tk * dv..(s + 1) * tk * dv],
            m,
            &x.g[s * tq * dv..(s + 1) * tq * dv],
            tq,
            tk,
            d,
            dv,
            scale,
        );
        let what = format!(
            "lead {lead:?} tq {tq} tk {tk} d {d} dv {dv} mask {mask_kind} slice {s} {what}"
        );
        for (name, got, want, w) in [
            ("dq", got[0], &dq, tq * d),
            ("dk", got[1], &dk, tk * d),
            ("dv", got[2], &dvv, tk * dv),
        ] {
            assert_close(
                &format!("{name} {what}"),
                &got[s * w..(s + 1) * w],
                want,
                ATOL,
                RTOL,
            );
        }
    }
}

fn shape(lead: &[usize], t: usize, w: usize) -> Vec<usize> {
    let mut s = lead.to_vec();
    s.extend([t, w]);
    s
}

/// Through the tape (attention_var and the adapter's variant).
fn check_tape(case: &Case) {
    let ctx = ctx();
    let &(lead, tq, tk, d, dv, _) = case;
    let x = data(case);
    let mask =
        (x.mask_slices > 0).then(|| Tensor::from_slice(&ctx, &x.mask, &x.mask_shape).unwrap());
    let tape = Tape::new();
    let q = tape.leaf(Tensor::from_slice(&ctx, &x.q, &shape(lead, tq, d)).unwrap());
    let k = tape.leaf(Tensor::from_slice(&ctx, &x.k, &shape(lead, tk, d)).unwrap());
    let v = tape.leaf(Tensor::from_slice(&ctx, &x.v, &shape(lead, tk, dv)).unwrap());
    let y = attention_var(&q, &k, &v, mask.as_ref(), None).unwrap();
    let grads = tape
        .backward_with(&y, Tensor::from_slice(&ctx, &x.g, y.shape()).unwrap())
        .unwrap();
    let got = [&q, &k, &v].map(|t| grads.get(t).unwrap().to_vec().unwrap());
    check_against_reference(case, &x, [&got[0], &got[1], &got[2]], "tape");
}

/// The backward kernels directly, with a forced variant and launch size.
fn check_direct(case: &Case, config: BackwardConfig) {
    let ctx = ctx();
    let &(lead, tq, tk, d, dv, _) = case;
    let x = data(case);
    let mask =
        (x.mask_slices > 0).then(|| Tensor::from_slice(&ctx, &x.mask, &x.mask_shape).unwrap());
    let q = Tensor::from_slice(&ctx, &x.q, &shape(lead, tq, d)).unwrap();
    let k = Tensor::from_slice(&ctx, &x.k, &shape(lead, tk, d)).unwrap();
    let v = Tensor::from_slice(&ctx, &x.v, &shape(lead, tk, dv)).unwrap();
    let g = Tensor::from_slice(&ctx, &x.g, &shape(lead, tq, dv)).unwrap();
    let scale = 1.0 / (d as f32).sqrt();
    let fwd = attention(&q, &k, &v, mask.as_ref(), Some(scale)).unwrap();
    let r = attention_backward_with(
        &q,
        &k,
        &v,
        mask.as_ref(),
        scale,
        &fwd.out,
        &fwd.lse,
        &g,
        config,
    )
    .unwrap();
    let got = [&r.dq, &r.dk, &r.dv].map(|t| t.to_vec().unwrap());
    check_against_reference(
        case,
        &x,
        [&got[0], &got[1], &got[2]],
        &format!("{config:?}"),
    );
}

#[test]
fn device_backward_matches_reference() {
    for case in CASES.iter().chain(DEFAULT_ONLY) {
        check_tape(case);
    }
}

#[test]
fn every_variant_matches_reference() {
    for variant in BackwardVariant::available(&ctx()) {
        for case in CASES {
            let config = BackwardConfig {
                variant: Some(variant),
                ..BackwardConfig::default()
            };
            check_direct(case, config);
        }
    }
}

#[test]
fn head_dims_as_pipeline_constants() {
    // The GPUs' specialised pipelines (loops of constant length), forced
    // here at small dims so that lavapipe compiles them quickly.
    for case in [(&[2usize][..], 7, 5, 7, 3, 1), (&[2], 9, 6, 8, 12, 2)] {
        let config = BackwardConfig {
            variant: Some(BackwardVariant::Lanes),
            fixed_dims: Some(true),
            ..BackwardConfig::default()
        };
        check_direct(&case, config);
    }
}

#[test]
fn launches_split_by_slices() {
    // 5 slices in launches of 2 (the split that keeps the P/dS matrix within
    // the storage binding limit), with a per-slice mask.
    for variant in BackwardVariant::available(&ctx()) {
        let config = BackwardConfig {
            variant: Some(variant),
            launch_slices: Some(2),
            ..BackwardConfig::default()
        };
        check_direct(&(&[5], 9, 10, 20, 12, 2), config);
    }
}

#[test]
fn zero_queries_give_zero_key_gradients() {
    let ctx = ctx();
    let q = Tensor::zeros(&ctx, &[2, 0, 8]);
    let k = Tensor::from_slice(&ctx, &rand_vec(2 * 3 * 8, 1), &[2, 3, 8]).unwrap();
    let v = Tensor::from_slice(&ctx, &rand_vec(2 * 3 * 4, 2), &[2, 3, 4]).unwrap();
    let (out, lse) = (
        Tensor::zeros(&ctx, &[2, 0, 4]),
        Tensor::zeros(&ctx, &[2, 0]),
    );
    // Pooled buffers hold stale data: fill some with non-zeros first.
    drop(Tensor::from_slice(&ctx, &[7.0; 48], &[48]).unwrap());
    let r = attention_backward(&q, &k, &v, None, 0.5, &out, &lse, &out).unwrap();
    assert_eq!(r.dq.shape(), &[2, 0, 8]);
    assert!(r.dk.to_vec().unwrap().iter().all(|&x| x == 0.0));
    assert!(r.dv.to_vec().unwrap().iter().all(|&x| x == 0.0));
}

#[test]
fn errors_name_the_shapes() {
    let ctx = ctx();
    let z = |s: &[usize]| Tensor::zeros(&ctx, s);
    let (q, k, v) = (z(&[2, 5, 8]), z(&[2, 6, 8]), z(&[2, 6, 4]));
    let (out, lse) = (z(&[2, 5, 4]), z(&[2, 5]));
    let e = attention_backward(&q, &k, &v, None, 0.5, &out, &lse, &z(&[2, 5, 3]))
        .err()
        .expect("an error")
        .to_string();
    assert!(
        e.contains("dout [2, 5, 3]") && e.contains("[2, 5, 4]"),
        "{e}"
    );
    let e = attention_backward(&q, &z(&[2, 6, 7]), &v, None, 0.5, &out, &lse, &out)
        .err()
        .expect("an error")
        .to_string();
    assert!(e.contains("[2, 6, 7]") && e.contains("Tk, d"), "{e}");
    let mask = z(&[3, 5, 6]);
    let e = attention_backward(&q, &k, &v, Some(&mask), 0.5, &out, &lse, &out)
        .err()
        .expect("an error")
        .to_string();
    assert!(e.contains("mask [3, 5, 6]") && e.contains("prefix"), "{e}");
    let e = attention_backward(
        &z(&[2, 5, 8]),
        &z(&[2, 0, 8]),
        &z(&[2, 0, 4]),
        None,
        0.5,
        &out,
        &lse,
        &out,
    )
    .err()
    .expect("an error")
    .to_string();
    assert!(e.contains("zero keys"), "{e}");
    let big = z(&[1, 2, 513]);
    let e = attention_backward(&big, &big, &big, None, 0.5, &big, &z(&[1, 2]), &big)
        .err()
        .expect("an error")
        .to_string();
    assert!(e.contains("513") && e.contains("512"), "{e}");
}
