//! The device RNG and Gumbel sampling against the reference: reproducibility
//! by seed and offset, uniforms bit-identical to the reference, Gumbel noise
//! and samples matching the reference draw by draw, chi-square tests of the
//! sample frequencies, and no NaN/inf for extreme logits.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::gumbel::{gumbel_max_sample, gumbel_noise, gumbel_softmax, uniform};
use latentact::Tensor;
use latentact_reference::gumbel as reference;

/// Device Gumbel noise vs the f64 reference: measured worst 1.1e-6 over 2^20
/// draws on lavapipe (about one f32 ulp of g ~ 12).
const NOISE_ATOL: f32 = 2e-6;
const NOISE_RTOL: f32 = 2e-7;
/// Soft Gumbel-softmax: exp of scores carrying the noise error / tau.
const SOFT_ATOL: f32 = 1e-6;
const SOFT_RTOL: f32 = 3e-5;
/// Chi-square critical value for 4 degrees of freedom (K = 5) at p = 0.001.
const CHI2_CRIT_4DOF_P001: f64 = 18.467;

fn softmax(logits: &[f64]) -> Vec<f64> {
    let m = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = logits.iter().map(|&v| (v - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

fn chi_square(counts: &[usize], probs: &[f64]) -> f64 {
    let n: usize = counts.iter().sum();
    counts
        .iter()
        .zip(probs)
        .map(|(&o, &p)| {
            let e = p * n as f64;
            (o as f64 - e).powi(2) / e
        })
        .sum()
}

/// The same logits row repeated `rows` times.
fn repeated(ctx: &std::sync::Arc<latentact::Context>, row: &[f32], rows: usize) -> Tensor {
    let data: Vec<f32> = (0..rows).flat_map(|_| row.iter().cloned()).collect();
    Tensor::from_slice(ctx, &data, &[rows, row.len()]).unwrap()
}

#[test]
fn same_seed_and_offset_give_the_same_draws() {
    let ctx = ctx();
    let a = uniform(&ctx, 1000, 5, 0).unwrap().to_vec().unwrap();
    let b = uniform(&ctx, 1000, 5, 0).unwrap().to_vec().unwrap();
    assert_eq!(a, b);
    let other_seed = uniform(&ctx, 1000, 6, 0).unwrap().to_vec().unwrap();
    let differ = a.iter().zip(&other_seed).filter(|(x, y)| x != y).count();
    assert!(
        differ > 990,
        "seeds 5 and 6 agree in {} of 1000",
        1000 - differ
    );
    // Element i uses counter offset + i.
    let shifted = uniform(&ctx, 1000, 5, 3).unwrap().to_vec().unwrap();
    assert_eq!(&shifted[..997], &a[3..]);

    let logits = Tensor::from_slice(&ctx, &rand_vec(64 * 7, 1), &[64, 7]).unwrap();
    let s1 = gumbel_max_sample(&logits, 0.5, 11, 100)
        .unwrap()
        .to_vec_u32()
        .unwrap();
    let s2 = gumbel_max_sample(&logits, 0.5, 11, 100)
        .unwrap()
        .to_vec_u32()
        .unwrap();
    assert_eq!(s1, s2);
    let s3 = gumbel_max_sample(&logits, 0.5, 12, 100)
        .unwrap()
        .to_vec_u32()
        .unwrap();
    let differ = s1.iter().zip(&s3).filter(|(x, y)| x != y).count();
    assert!(
        differ >= 10,
        "seeds 11 and 12 give {differ}/64 different samples"
    );
    for hard in [false, true] {
        let y1 = gumbel_softmax(&logits, 0.5, 11, 100, hard)
            .unwrap()
            .to_vec()
            .unwrap();
        let y2 = gumbel_softmax(&logits, 0.5, 11, 100, hard)
            .unwrap()
            .to_vec()
            .unwrap();
        assert_eq!(y1, y2, "hard {hard}");
    }

    // Row r uses counters offset + r*K + j: with equal rows, advancing the
    // offset by K shifts the samples by one row.
    let rows = repeated(&ctx, &[0.3, -0.2, 0.0, 1.0, 0.5], 40);
    let base = gumbel_max_sample(&rows, 1.0, 3, 0)
        .unwrap()
        .to_vec_u32()
        .unwrap();
    let next = gumbel_max_sample(&rows, 1.0, 3, 5)
        .unwrap()
        .to_vec_u32()
        .unwrap();
    assert_eq!(&next[..39], &base[1..]);
}

#[test]
fn device_uniforms_equal_reference_bit_for_bit() {
    let ctx = ctx();
    for &(n, seed, offset) in &[
        (1usize, 0u32, 0u32),
        (1000, 1, 0),
        (65537, 42, 123_456),
        (300, u32::MAX, u32::MAX - 100), // the counter wraps past 2^32
    ] {
        let got = uniform(&ctx, n, seed, offset).unwrap().to_vec().unwrap();
        let want = reference::uniform(n, seed, offset);
        let mismatches = got
            .iter()
            .zip(&want)
            .filter(|(g, w)| g.to_bits() != w.to_bits())
            .count();
        assert_eq!(mismatches, 0, "n {n} seed {seed} offset {offset}");
        assert!(got.iter().all(|&u| u > 0.0 && u < 1.0));
    }
}

#[test]
fn device_gumbel_noise_matches_reference() {
    let ctx = ctx();
    for &(shape, seed, offset) in &[
        (&[65537usize][..], 9u32, 0u32),
        (&[17, 33][..], 77, 5_000_000),
        (&[3, 1, 5][..], u32::MAX, u32::MAX - 7),
    ] {
        let n: usize = shape.iter().product();
        let got = gumbel_noise(&ctx, shape, seed, offset).unwrap();
        assert_eq!(got.shape(), shape);
        let got = got.to_vec().unwrap();
        assert!(
            got.iter().all(|g| g.is_finite()),
            "{shape:?}: non-finite noise"
        );
        let want: Vec<f32> = reference::gumbel_noise(n, seed, offset)
            .iter()
            .map(|&g| g as f32)
            .collect();
        assert_close(
            &format!("gumbel noise {shape:?} seed {seed}"),
            &got,
            &want,
            NOISE_ATOL,
            NOISE_RTOL,
        );
    }
}

#[test]
fn samples_match_reference_draw_by_draw() {
    let ctx = ctx();
    for &(n, k, tau, seed, offset) in &[
        (1usize, 1usize, 1.0f32, 0u32, 0u32),
        (37, 13, 0.7, 4, 999),
        (65, 130, 0.5, 8, 1 << 30),
        (200, 5, 2.0, 1, 0),
    ] {
        let x: Vec<f32> = rand_vec(n * k, 500 + k as u64)
            .iter()
            .map(|v| 3.0 * v)
            .collect();
        let logits = Tensor::from_slice(&ctx, &x, &[n, k]).unwrap();
        let what = format!("n {n} k {k} tau {tau} seed {seed}");
        let g = reference::gumbel_noise(n * k, seed, offset);
        // Rows whose best two reference scores are closer than the noise
        // tolerance may legitimately pick either.
        let near_tie = |scores: &dyn Fn(usize) -> f64| {
            let mut s: Vec<f64> = (0..k).map(scores).collect();
            s.sort_by(|a, b| b.partial_cmp(a).unwrap());
            k > 1 && s[0] - s[1] < 1e-4 * (1.0 + s[0].abs())
        };

        let got = gumbel_max_sample(&logits, tau, seed, offset).unwrap();
        assert_eq!(got.shape(), &[n]);
        let got = got.to_vec_u32().unwrap();
        let want = reference::gumbel_max_sample(&x, n, k, tau, seed, offset);
        for r in 0..n {
            let score = |j: usize| x[r * k + j] as f64 / tau as f64 + g[r * k + j];
            assert!(
                got[r] == want[r] || near_tie(&score),
                "{what}: gumbel_max row {r}: got {} want {}",
                got[r],
                want[r]
            );
        }

        let soft = gumbel_softmax(&logits, tau, seed, offset, false).unwrap();
        assert_eq!(soft.shape(), &[n, k]);
        let want_soft = reference::gumbel_softmax(&x, n, k, tau, seed, offset, false);
        assert_close(
            &format!("{what} soft"),
            &soft.to_vec().unwrap(),
            &want_soft,
            SOFT_ATOL,
            SOFT_RTOL,
        );

        let hard = gumbel_softmax(&logits, tau, seed, offset, true)
            .unwrap()
            .to_vec()
            .unwrap();
        let want_hard = reference::gumbel_softmax(&x, n, k, tau, seed, offset, true);
        for r in 0..n {
            let row = &hard[r * k..(r + 1) * k];
            assert_eq!(
                row.iter().filter(|&&v| v == 1.0).count(),
                1,
                "{what}: row {r}"
            );
            assert_eq!(
                row.iter().filter(|&&v| v == 0.0).count(),
                k - 1,
                "{what}: row {r}"
            );
            let score = |j: usize| (x[r * k + j] as f64 + g[r * k + j]) / tau as f64;
            assert!(
                row == &want_hard[r * k..(r + 1) * k] || near_tie(&score),
                "{what}: hard row {r}"
            );
        }
    }
}

#[test]
fn sample_frequencies_follow_the_softmax() {
    // 20000 rows of the same logits: each row is an independent draw.
    let ctx = ctx();
    let row = [1.0f32, 0.5, 0.0, -0.5, -2.0];
    let rows = 20_000;
    let logits = repeated(&ctx, &row, rows);
    let counts = |idx: &[u32]| {
        let mut c = [0usize; 5];
        for &i in idx {
            c[i as usize] += 1;
        }
        c
    };
    let scaled = |tau: f64| softmax(&row.iter().map(|&l| l as f64 / tau).collect::<Vec<_>>());
    for (tau, seed) in [(1.0f32, 2024u32), (0.5, 7)] {
        let idx = gumbel_max_sample(&logits, tau, seed, 0)
            .unwrap()
            .to_vec_u32()
            .unwrap();
        let c = counts(&idx);
        let chi2 = chi_square(&c, &scaled(tau as f64));
        assert!(
            chi2 < CHI2_CRIT_4DOF_P001,
            "gumbel_max tau {tau}: counts {c:?}, chi2 {chi2:.2} >= {CHI2_CRIT_4DOF_P001}"
        );
        // The test has power: the same counts against the untempered softmax
        // (for tau 0.5) or a sharper one (for tau 1) fail by far.
        let wrong = scaled(if tau == 1.0 { 0.5 } else { 1.0 });
        let chi2_wrong = chi_square(&c, &wrong);
        assert!(
            chi2_wrong > 10.0 * CHI2_CRIT_4DOF_P001,
            "tau {tau}: {chi2_wrong:.1}"
        );
    }
    // Hard Gumbel-softmax samples softmax(logits) whatever tau is.
    let y = gumbel_softmax(&logits, 0.5, 99, 0, true)
        .unwrap()
        .to_vec()
        .unwrap();
    let idx: Vec<u32> = (0..rows)
        .map(|r| (0..5).find(|&j| y[r * 5 + j] == 1.0).unwrap() as u32)
        .collect();
    let c = counts(&idx);
    let chi2 = chi_square(&c, &scaled(1.0));
    assert!(
        chi2 < CHI2_CRIT_4DOF_P001,
        "hard gumbel_softmax tau 0.5: counts {c:?}, chi2 {chi2:.2}"
    );
}

#[test]
fn extreme_logits_never_give_nan_or_inf() {
    let ctx = ctx();
    let inf = f32::INFINITY;
    let rows: [[f32; 4]; 7] = [
        [1e30, 0.0, -1e30, 5.0],
        [3e38, 3e38, -3e38, 0.0],
        [-inf, -inf, 0.0, -inf],
        [inf, 0.0, -inf, 1.0],
        [-inf, -inf, -inf, -inf],
        [-3.4e38, -3.4e38, 3.4e38, -1e38],
        [1e-30, -1e-30, 0.0, 1e-38],
    ];
    let flat: Vec<f32> = rows.iter().flatten().cloned().collect();
    let logits = Tensor::from_slice(&ctx, &flat, &[7, 4]).unwrap();
    for tau in [1e-3f32, 0.5, 1.0, 4.0] {
        for seed in 0..4u32 {
            let idx = gumbel_max_sample(&logits, tau, seed, 17)
                .unwrap()
                .to_vec_u32()
                .unwrap();
            assert!(idx.iter().all(|&i| i < 4), "tau {tau}: {idx:?}");
            // Rows with one dominant finite or infinite logit.
            assert_eq!((idx[0], idx[2], idx[3], idx[5]), (0, 2, 0, 2), "tau {tau}");
            for hard in [false, true] {
                let y = gumbel_softmax(&logits, tau, seed, 17, hard)
                    .unwrap()
                    .to_vec()
                    .unwrap();
                for r in 0..7 {
                    let row = &y[r * 4..r * 4 + 4];
                    assert!(
                        row.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)),
                        "tau {tau} hard {hard} row {r}: {row:?}"
                    );
                    let sum: f32 = row.iter().sum();
                    assert!(
                        (sum - 1.0).abs() < 1e-5,
                        "tau {tau} hard {hard} row {r}: {row:?}"
                    );
                }
                assert!(y[0] > 0.999 && y[2 * 4 + 2] > 0.999 && y[3 * 4] > 0.999);
            }
        }
    }
}

#[test]
fn bad_arguments_are_clear_errors() {
    let ctx = ctx();
    let flat = Tensor::zeros(&ctx, &[10]);
    let err = gumbel_max_sample(&flat, 1.0, 0, 0).unwrap_err().to_string();
    assert!(err.contains("[10]") && err.contains("[N, K]"), "{err}");
    let logits = Tensor::zeros(&ctx, &[2, 3]);
    for tau in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let err = gumbel_softmax(&logits, tau, 0, 0, false)
            .unwrap_err()
            .to_string();
        assert!(err.contains("tau") && err.contains("[2, 3]"), "{err}");
    }
    let ints = Tensor::from_u32(&ctx, &[1, 2, 3, 4], &[2, 2]).unwrap();
    let err = gumbel_max_sample(&ints, 1.0, 0, 0).unwrap_err().to_string();
    assert!(err.contains("logits") && err.contains("U32"), "{err}");
}

#[test]
fn cli_ops_take_tau_seed_offset_and_hard() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let (n, k) = (6, 9);
    let x = rand_vec(n * k, 3);
    let logits = Tensor::from_slice(&ctx, &x, &[n, k]).unwrap();
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert("logits".into(), logits.clone());
    let mut attrs = Attrs::default();
    attrs.set("tau", 0.5);
    attrs.set("seed", 21);
    attrs.set("offset", 1000);
    let out = (find("gumbel_max").unwrap().run)(&inputs, &attrs).unwrap();
    assert_eq!(out[0].0, "indices");
    let direct = gumbel_max_sample(&logits, 0.5, 21, 1000).unwrap();
    assert_eq!(out[0].1.to_vec_u32().unwrap(), direct.to_vec_u32().unwrap());
    attrs.set("hard", true);
    let out = (find("gumbel_softmax").unwrap().run)(&inputs, &attrs).unwrap();
    assert_eq!(out[0].0, "y");
    let direct = gumbel_softmax(&logits, 0.5, 21, 1000, true).unwrap();
    assert_eq!(out[0].1.to_vec().unwrap(), direct.to_vec().unwrap());
    attrs.set("tau", "zero");
    let err = (find("gumbel_softmax").unwrap().run)(&inputs, &attrs)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("tau"), "{err}");
}

/// gumbel_softmax with the caller's noise: Gumbel samples or uniforms, soft
/// and hard, against the reference; the uniforms of the device generator
/// given back as input reproduce the generator's own sample to the bit; and
/// the gradient (soft, and hard's straight-through) against the reference.
#[test]
fn gumbel_softmax_with_given_noise_forward_and_backward() {
    use latentact::autograd::{vq as ag, Tape};
    use latentact::ops::gumbel::{gumbel_softmax, gumbel_softmax_given, uniform, GivenNoise};
    let ctx = ctx();
    let (n, k) = (7usize, 13usize);
    let logits0: Vec<f32> = rand_vec(n * k, 61).iter().map(|v| 3.0 * v).collect();
    let u0: Vec<f32> = rand_vec(n * k, 62)
        .iter()
        .map(|v| (0.5 * (v + 1.0)).clamp(1e-6, 1.0 - 1e-6))
        .collect();
    let g_from_u = latentact_reference::gumbel::gumbel_from_uniform(&u0);
    let g0: Vec<f32> = g_from_u.iter().map(|&g| g as f32).collect();
    let g0_64: Vec<f64> = g0.iter().map(|&g| g as f64).collect();
    let logits = Tensor::from_slice(&ctx, &logits0, &[n, k]).unwrap();
    let tu = Tensor::from_slice(&ctx, &u0, &[n, k]).unwrap();
    let tg = Tensor::from_slice(&ctx, &g0, &[n, k]).unwrap();
    for tau in [1.0f32, 0.5] {
        for hard in [false, true] {
            for (noise, kind, g) in [
                (&tg, GivenNoise::Gumbel, &g0_64),
                (&tu, GivenNoise::Uniform, &g_from_u),
            ] {
                let what = format!("tau {tau} hard {hard} {kind:?}");
                let got = gumbel_softmax_given(&logits, noise, kind, tau, hard)
                    .unwrap()
                    .to_vec()
                    .unwrap();
                let want =
                    latentact_reference::gumbel::gumbel_softmax_given(&logits0, n, k, g, tau, hard);
                assert_close(&what, &got, &want, 2e-6, 1e-4);

                let tape = Tape::new();
                let lv = tape.leaf(logits.clone());
                let y = ag::gumbel_softmax_given(&lv, noise, kind, tau, hard).unwrap();
                let dy = rand_vec(n * k, 63);
                let grads = tape
                    .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[n, k]).unwrap())
                    .unwrap();
                let want_dx = latentact_reference::gumbel::gumbel_softmax_given_backward(
                    &logits0, n, k, g, tau, &dy,
                );
                assert_close(
                    &format!("{what} d logits"),
                    &grads.get(&lv).unwrap().to_vec().unwrap(),
                    &want_dx,
                    2e-6,
                    1e-4,
                );
            }
        }
    }
    // The generator's uniforms, given back, give the generator's sample.
    let (seed, offset) = (5u32, 1000u32);
    let u = uniform(&ctx, n * k, seed, offset)
        .unwrap()
        .reshape(&[n, k])
        .unwrap();
    let given = gumbel_softmax_given(&logits, &u, GivenNoise::Uniform, 0.7, false)
        .unwrap()
        .to_vec()
        .unwrap();
    let own = gumbel_softmax(&logits, 0.7, seed, offset, false)
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(given, own, "given uniforms vs the generator's own noise");
    // The noise must have the logits' shape.
    let err = gumbel_softmax_given(
        &logits,
        &tg.reshape(&[k, n]).unwrap(),
        GivenNoise::Gumbel,
        1.0,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("noise") && err.contains(&format!("[{n}, {k}]")),
        "{err}"
    );
}
