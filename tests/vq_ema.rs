//! The VQ codebook machinery against the reference: the EMA update with
//! dead-code reset (scalar and vec4 kernels), the initialisation from the
//! first batch, quantize dropout, and the differentiable pieces
//! (straight-through, Gumbel-softmax with its straight-through gradient).

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::{vq, Tape};
use latentact::nn::HostRng;
use latentact::ops::vq_ema::{
    ema_update, init_codebook, quantize_dropout_cutoff, DeadCodeReset, EmaCodebook,
    DEFAULT_DEAD_THRESHOLD, DEFAULT_DECAY,
};
use latentact::{DType, Tensor};
use latentact_reference::{gumbel as gumbel_ref, softmax_backward, vq_ema as reference};

/// f32 sums of up to N rows (|x| <= 1) and one division, vs f64.
const ATOL: f32 = 1e-5;
const RTOL: f32 = 1e-5;

/// A state whose counts put every code clearly on one side of the threshold
/// after the update (the device rounds in f32, the reference in f64).
fn state(k: usize, d: usize, seed: u64) -> reference::EmaState {
    let levels = [0.3f32, 0.9, 1.02, 2.0, 7.5];
    reference::EmaState {
        codebook: rand_vec(k * d, seed),
        code_sum: rand_vec(k * d, seed + 1).iter().map(|v| 3.0 * v).collect(),
        code_count: (0..k)
            .map(|i| levels[(i * 7 + seed as usize) % 5])
            .collect(),
    }
}

fn upload(
    ctx: &std::sync::Arc<latentact::Context>,
    s: &reference::EmaState,
    k: usize,
    d: usize,
) -> EmaCodebook {
    EmaCodebook {
        codebook: Tensor::from_slice(ctx, &s.codebook, &[k, d]).unwrap(),
        code_sum: Tensor::from_slice(ctx, &s.code_sum, &[k, d]).unwrap(),
        code_count: Tensor::from_slice(ctx, &s.code_count, &[k]).unwrap(),
    }
}

/// Batch assignments that leave about half the codes unused (even codes only).
fn assignments(n: usize, k: usize, seed: u64) -> Vec<u32> {
    let half = k.div_ceil(2);
    rand_vec(n, seed)
        .iter()
        .map(|v| ((((v + 1.0) * 0.5 * half as f32) as usize).min(half - 1) * 2) as u32)
        .collect()
}

#[test]
fn ema_update_matches_reference() {
    let ctx = ctx();
    // Both resets: ours (a row by the RNG) and the official first K rows
    // (with the tile's noise where N < K: (64, 7, 128) in the scalar kernel,
    // (20, 8, 33) in the vec4 one).
    for (reset, want_reset) in [
        (DeadCodeReset::Random, reference::Reset::Random),
        (DeadCodeReset::FirstRows, reference::Reset::FirstRows),
    ] {
        ema_update_matches_reference_with(&ctx, reset, want_reset);
    }
}

fn ema_update_matches_reference_with(
    ctx: &std::sync::Arc<latentact::Context>,
    reset: DeadCodeReset,
    want_reset: reference::Reset,
) {
    // (N, D, K): scalar kernel where D % 4 != 0.
    let shapes = [
        (1, 1, 1),
        (7, 3, 5),
        (33, 8, 17),
        (130, 32, 65),
        (64, 7, 128),
        (20, 8, 33),
        (960, 128, 128),
    ];
    for (case, &(n, d, k)) in shapes.iter().enumerate() {
        let seed = 10 * case as u64;
        let s = state(k, d, seed);
        let x = rand_vec(n * d, seed + 2);
        let idx = assignments(n, k, seed + 3);
        let (mu, thr) = (DEFAULT_DECAY, DEFAULT_DEAD_THRESHOLD);
        let (want, want_counts) =
            reference::ema_update(&s, &x, n, d, &idx, mu, thr, want_reset, 7, 100);
        for (code, &c) in want.code_count.iter().enumerate() {
            assert!(
                (c - thr).abs() > 1e-4,
                "case {case} code {code}: count {c} at the threshold"
            );
        }
        let got = ema_update(
            &upload(ctx, &s, k, d),
            &Tensor::from_slice(ctx, &x, &[n, d]).unwrap(),
            &Tensor::from_u32(ctx, &idx, &[n]).unwrap(),
            mu,
            thr,
            reset,
            7,
            100,
        )
        .unwrap();
        let what = format!("N {n} D {d} K {k} {reset:?}");
        assert_eq!(
            got.batch_counts.to_vec_u32().unwrap(),
            want_counts,
            "{what}"
        );
        let st = &got.state;
        assert_close(
            &format!("count {what}"),
            &st.code_count.to_vec().unwrap(),
            &want.code_count,
            ATOL,
            RTOL,
        );
        assert_close(
            &format!("sum {what}"),
            &st.code_sum.to_vec().unwrap(),
            &want.code_sum,
            ATOL,
            RTOL,
        );
        let codebook = st.codebook.to_vec().unwrap();
        assert_close(
            &format!("codebook {what}"),
            &codebook,
            &want.codebook,
            ATOL,
            1e-4,
        );
        // Dead codes hold an exact copy of a batch row (the official reset
        // adds noise when N < K).
        let dead = want.code_count.iter().filter(|&&c| c < thr).count();
        assert!(
            case == 0 || (dead > 0 && dead < k),
            "{what}: {dead} dead codes"
        );
        for code in 0..k {
            if want.code_count[code] < thr && (reset == DeadCodeReset::Random || n >= k) {
                let r = match reset {
                    DeadCodeReset::Random => reference::reset_row(code, n, 7, 100),
                    DeadCodeReset::FirstRows => code,
                };
                assert_eq!(
                    &codebook[code * d..(code + 1) * d],
                    &x[r * d..(r + 1) * d],
                    "{what} code {code}"
                );
            }
        }
    }
}

#[test]
fn dead_code_reset_follows_the_rng_stream() {
    let ctx = ctx();
    let (n, d, k) = (50, 4, 16);
    // Every code dead: count 0 before, no rows assigned (all indices >= K
    // match nothing).
    let s = reference::EmaState {
        codebook: vec![0.0; k * d],
        code_sum: vec![0.0; k * d],
        code_count: vec![0.0; k],
    };
    let x = rand_vec(n * d, 1);
    let tx = Tensor::from_slice(&ctx, &x, &[n, d]).unwrap();
    let idx = Tensor::from_u32(&ctx, &vec![k as u32; n], &[n]).unwrap();
    let run = |seed, offset| {
        ema_update(
            &upload(&ctx, &s, k, d),
            &tx,
            &idx,
            0.99,
            1.0,
            DeadCodeReset::Random,
            seed,
            offset,
        )
        .unwrap()
        .state
        .codebook
        .to_vec()
        .unwrap()
    };
    let a = run(3, 0);
    assert_eq!(a, run(3, 0), "same seed and offset, same resets");
    let b = run(3, k as u32);
    assert_ne!(a, b, "the next offsets pick other rows");
    for code in 0..k {
        let r = reference::reset_row(code, n, 3, k as u32);
        assert_eq!(
            &b[code * d..(code + 1) * d],
            &x[r * d..(r + 1) * d],
            "code {code}"
        );
    }
}

#[test]
fn init_from_the_first_batch_matches_reference() {
    let ctx = ctx();
    // N >= K: the first K rows exactly; N < K: noisy repeats (the device's
    // log and cos against the reference's f64: noise std 0.01 / sqrt(D)).
    for (case, &(n, d, k)) in [(40, 8, 32), (9, 5, 9), (5, 16, 12), (3, 3, 7)]
        .iter()
        .enumerate()
    {
        let x = rand_vec(n * d, 50 + case as u64);
        let got =
            init_codebook(&Tensor::from_slice(&ctx, &x, &[n, d]).unwrap(), k, 11, 1000).unwrap();
        let want = reference::init_codebook(&x, n, d, k, 11, 1000);
        let what = format!("N {n} D {d} K {k}");
        let codebook = got.codebook.to_vec().unwrap();
        if n >= k {
            assert_eq!(codebook, want.codebook, "{what}");
        } else {
            assert_close(&what, &codebook, &want.codebook, 2e-6, 1e-6);
            assert_ne!(
                codebook[..d],
                codebook[n * d..(n + 1) * d],
                "{what}: copies differ"
            );
        }
        assert_eq!(
            got.code_sum.to_vec().unwrap(),
            codebook,
            "{what}: sum = codebook"
        );
        assert_eq!(got.code_count.to_vec().unwrap(), want.code_count, "{what}");
    }
}

#[test]
fn quantize_dropout_cutoff_matches_reference() {
    let (q, p) = (6, 0.2);
    let mut rng = HostRng::new(42);
    let mut dropped = 0;
    let mut seen = [0usize; 7];
    let trials = 20000;
    for _ in 0..trials {
        let mut twin = rng.clone();
        let (u_drop, u_layer) = (twin.uniform(), twin.uniform());
        let layers = quantize_dropout_cutoff(&mut rng, q, p);
        assert_eq!(
            layers,
            reference::quantize_dropout_cutoff(u_drop, u_layer, q, p)
        );
        // Both draws are consumed whatever the outcome.
        assert_eq!(rng.next_u64(), twin.next_u64());
        seen[layers] += 1;
        dropped += (layers < q) as usize;
    }
    // P(fewer than q layers) = p (q - 1) / q = 1/6; each cutoff 1..q-1 has p / q.
    let frac = dropped as f64 / trials as f64;
    assert!((frac - p * 5.0 / 6.0).abs() < 0.01, "{frac}");
    assert_eq!(seen[0], 0);
    for &count in &seen[1..q] {
        let f = count as f64 / trials as f64;
        assert!((f - p / q as f64).abs() < 0.008, "{seen:?}");
    }
    assert_eq!(quantize_dropout_cutoff(&mut rng, q, 0.0), q);
    assert!(quantize_dropout_cutoff(&mut rng, q, 1.0) <= q);
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let s = upload(&ctx, &state(4, 3, 0), 4, 3);
    let x = Tensor::zeros(&ctx, &[5, 3]);
    let idx = Tensor::from_u32(&ctx, &[0; 5], &[5]).unwrap();
    let err =
        |r: latentact::Result<latentact::ops::vq_ema::EmaUpdate>| r.err().unwrap().to_string();
    let e = err(ema_update(
        &s,
        &Tensor::zeros(&ctx, &[5, 2]),
        &idx,
        0.99,
        1.0,
        DeadCodeReset::Random,
        0,
        0,
    ));
    assert!(e.contains("[4, 3]") && e.contains("D = 2"), "{e}");
    let e = err(ema_update(
        &s,
        &x,
        &Tensor::zeros(&ctx, &[5]),
        0.99,
        1.0,
        DeadCodeReset::Random,
        0,
        0,
    ));
    assert!(e.contains("indices") && e.contains("U32"), "{e}");
    let idx4 = Tensor::from_u32(&ctx, &[0; 4], &[4]).unwrap();
    let e = err(ema_update(
        &s,
        &x,
        &idx4,
        0.99,
        1.0,
        DeadCodeReset::Random,
        0,
        0,
    ));
    assert!(e.contains("indices [4]") && e.contains("[5]"), "{e}");
    let bad_count = EmaCodebook {
        code_count: Tensor::zeros(&ctx, &[3]),
        ..s.clone()
    };
    let e = err(ema_update(
        &bad_count,
        &x,
        &idx,
        0.99,
        1.0,
        DeadCodeReset::Random,
        0,
        0,
    ));
    assert!(e.contains("code_count [3]"), "{e}");
    let e = err(ema_update(
        &s,
        &x,
        &idx,
        1.5,
        1.0,
        DeadCodeReset::Random,
        0,
        0,
    ));
    assert!(e.contains("decay 1.5"), "{e}");
    let e = init_codebook(&Tensor::zeros(&ctx, &[0, 3]), 4, 0, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("[0, 3]"), "{e}");
    let _ = DType::U32;
}

#[test]
fn straight_through_passes_the_value_of_x_q_and_the_gradient_to_x() {
    let ctx = ctx();
    let x = rand_vec(12, 1);
    let xq = rand_vec(12, 2);
    let g = rand_vec(12, 3);
    let tape = Tape::new();
    let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &[3, 4]).unwrap());
    let y = vq::straight_through(&xv, &Tensor::from_slice(&ctx, &xq, &[3, 4]).unwrap()).unwrap();
    assert_eq!(y.value.to_vec().unwrap(), xq);
    let grads = tape
        .backward_with(&y, Tensor::from_slice(&ctx, &g, &[3, 4]).unwrap())
        .unwrap();
    assert_eq!(grads.get(&xv).unwrap().to_vec().unwrap(), g);
    let err = vq::straight_through(&xv, &Tensor::zeros(&ctx, &[4, 3]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("[4, 3]") && err.contains("[3, 4]"), "{err}");
}

/// d/dlogits of sum(dy * softmax((logits + g) / tau)) by the reference:
/// softmax backward at z = (logits + g) / tau, divided by tau.
fn gumbel_softmax_grad_ref(
    logits: &[f32],
    dy: &[f32],
    k: usize,
    tau: f32,
    seed: u32,
    offset: u32,
) -> Vec<f32> {
    let g = gumbel_ref::gumbel_noise(logits.len(), seed, offset);
    let z: Vec<f32> = logits
        .iter()
        .zip(&g)
        .map(|(&l, &g)| ((l as f64 + g) / tau as f64) as f32)
        .collect();
    softmax_backward::backward(&z, dy, k, false)
        .iter()
        .map(|v| v / tau)
        .collect()
}

#[test]
fn gumbel_softmax_reference_gradient_matches_finite_differences() {
    let (n, k, tau, seed, offset) = (2, 5, 0.5f32, 9, 30);
    let logits = rand_vec(n * k, 1);
    let dy = rand_vec(n * k, 2);
    let grad = gumbel_softmax_grad_ref(&logits, &dy, k, tau, seed, offset);
    let g = gumbel_ref::gumbel_noise(n * k, seed, offset);
    let loss = |l: &[f64]| -> f64 {
        let z: Vec<f64> = l
            .iter()
            .zip(&g)
            .map(|(l, g)| (l + g) / tau as f64)
            .collect();
        softmax_backward::softmax_f64(&z, k, false)
            .iter()
            .zip(&dy)
            .map(|(y, &d)| y * d as f64)
            .sum()
    };
    let l64: Vec<f64> = logits.iter().map(|&v| v as f64).collect();
    for i in 0..n * k {
        let (mut p, mut m) = (l64.clone(), l64.clone());
        p[i] += 1e-6;
        m[i] -= 1e-6;
        let fd = (loss(&p) - loss(&m)) / 2e-6;
        assert!(
            (fd - grad[i] as f64).abs() < 1e-5,
            "dlogits[{i}] {} vs {fd}",
            grad[i]
        );
    }
}

#[test]
fn gumbel_softmax_hard_is_one_hot_with_the_soft_gradient() {
    let ctx = ctx();
    for &(n, k) in &[(1usize, 1usize), (7, 5), (33, 128)] {
        let logits = rand_vec(n * k, k as u64);
        let dy = rand_vec(n * k, 1 + k as u64);
        let (tau, seed, offset) = (0.5, 4, 77);
        for hard in [false, true] {
            let tape = Tape::new();
            let lv = tape.leaf(Tensor::from_slice(&ctx, &logits, &[n, k]).unwrap());
            let y = vq::gumbel_softmax(&lv, tau, seed, offset, hard).unwrap();
            let value = y.value.to_vec().unwrap();
            let want = gumbel_ref::gumbel_softmax(&logits, n, k, tau, seed, offset, hard);
            let what = format!("{n}x{k} hard {hard}");
            if hard {
                assert_eq!(value, want, "{what}");
            } else {
                assert_close(&what, &value, &want, 1e-5, 1e-4);
            }
            let grads = tape
                .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[n, k]).unwrap())
                .unwrap();
            assert_close(
                &format!("dlogits {what}"),
                &grads.get(&lv).unwrap().to_vec().unwrap(),
                &gumbel_softmax_grad_ref(&logits, &dy, k, tau, seed, offset),
                1e-5,
                1e-4,
            );
        }
    }
}
