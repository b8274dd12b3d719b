//! The diffusion kernels against the reference at awkward shapes (one
//! element, one row, sizes that are not multiples of the workgroup, rank 3):
//! normal noise draw by draw, q_sample with a timestep per row, and the fused
//! sampler step for DDPM and DDIM coefficients, with and without guidance
//! and with generated or given noise.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::diffusion::NoiseSchedule;
use latentact::ops::diffusion::{normal, q_sample, sampler_step, Noise};
use latentact::Tensor;
use latentact_reference::diffusion as reference;

/// Device normals vs the f64 reference: measured worst 7.1e-7 absolute over
/// 2^16 draws on lavapipe (at z = -2.06; |z| up to 4.2), a few ulps.
const NORMAL_ATOL: f32 = 2e-6;
const NORMAL_RTOL: f32 = 1e-6;
/// The fused step: a few f32 roundings of O(1) terms.
const STEP_ATOL: f32 = 2e-6;
const STEP_RTOL: f32 = 1e-5;

const SHAPES: &[&[usize]] = &[&[1, 1], &[1, 67], &[3, 7], &[65, 1], &[5, 13, 3]];

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

#[test]
fn normal_matches_the_reference_draw_by_draw() {
    let ctx = ctx();
    for (n, seed, offset) in [(1, 0, 0), (63, 5, 3), (1 << 16, 9, 1_000_001)] {
        let got = normal(&ctx, &[n], seed, offset).unwrap().to_vec().unwrap();
        let want: Vec<f32> = reference::normal(n, seed, offset)
            .iter()
            .map(|&z| z as f32)
            .collect();
        assert_close(
            &format!("normal n {n} seed {seed} offset {offset}"),
            &got,
            &want,
            NORMAL_ATOL,
            NORMAL_RTOL,
        );
    }
    // The same (seed, offset) gives the same bits; draw i uses counters
    // offset + 2i and offset + 2i + 1.
    let a = normal(&ctx, &[2, 50], 4, 10).unwrap().to_vec().unwrap();
    assert_eq!(a, normal(&ctx, &[100], 4, 10).unwrap().to_vec().unwrap());
    let shifted = normal(&ctx, &[99], 4, 12).unwrap().to_vec().unwrap();
    assert_eq!(&shifted[..], &a[1..]);
    let other = normal(&ctx, &[100], 5, 10).unwrap().to_vec().unwrap();
    assert!(a.iter().zip(&other).filter(|(x, y)| x != y).count() > 95);
}

#[test]
fn q_sample_matches_the_reference_per_row() {
    let ctx = ctx();
    let schedule = NoiseSchedule::cosine(1000).unwrap();
    let table = schedule.q_table(&ctx).unwrap();
    for (k, shape) in SHAPES.iter().enumerate() {
        let rows = shape[0];
        let n: usize = shape.iter().product();
        let x0 = rand_vec(n, 10 + k as u64);
        // The first and last steps, and spread between.
        let t: Vec<u32> = (0..rows)
            .map(|r| [0, 999, 1, 500, 998, 250, 17][r % 7])
            .collect();
        let x0_dev = Tensor::from_slice(&ctx, &x0, shape).unwrap();
        let t_dev = Tensor::from_u32(&ctx, &t, &[rows]).unwrap();
        // Given noise.
        let eps = rand_vec(n, 20 + k as u64);
        let eps_dev = Tensor::from_slice(&ctx, &eps, shape).unwrap();
        let got = q_sample(&x0_dev, &t_dev, &table, Noise::Given(&eps_dev))
            .unwrap()
            .to_vec()
            .unwrap();
        let want = reference::q_sample(&x0, &t, &schedule.alphas_cumprod, &f64s(&eps), n / rows);
        assert_close(
            &format!("q_sample given {shape:?}"),
            &got,
            &want,
            STEP_ATOL,
            STEP_RTOL,
        );
        // Generated noise: the reference's draws.
        let (seed, offset) = (3 + k as u32, 17 * k as u32);
        let got = q_sample(&x0_dev, &t_dev, &table, Noise::Generator { seed, offset })
            .unwrap()
            .to_vec()
            .unwrap();
        let z = reference::normal(n, seed, offset);
        let want = reference::q_sample(&x0, &t, &schedule.alphas_cumprod, &z, n / rows);
        assert_close(
            &format!("q_sample rng {shape:?}"),
            &got,
            &want,
            STEP_ATOL,
            STEP_RTOL,
        );
    }
    // A timestep past the table is clamped to the last row.
    let x0 = Tensor::from_slice(&ctx, &[0.5, -2.0], &[2, 1]).unwrap();
    let eps = Tensor::from_slice(&ctx, &[1.0, 1.0], &[2, 1]).unwrap();
    let late = Tensor::from_u32(&ctx, &[999, 5000], &[2]).unwrap();
    let got = q_sample(&x0, &late, &table, Noise::Given(&eps))
        .unwrap()
        .to_vec()
        .unwrap();
    let want = reference::q_sample(
        &[0.5, -2.0],
        &[999, 999],
        &schedule.alphas_cumprod,
        &[1.0, 1.0],
        1,
    );
    assert_eq!(got, want);
}

#[test]
fn sampler_step_matches_the_ddpm_and_ddim_references() {
    let ctx = ctx();
    let schedule = NoiseSchedule::cosine(1000).unwrap();
    let ab = &schedule.alphas_cumprod;
    for (k, shape) in SHAPES.iter().enumerate() {
        let n: usize = shape.iter().product();
        let x_t = rand_vec(n, 30 + k as u64);
        let cond = rand_vec(n, 40 + k as u64);
        let uncond = rand_vec(n, 50 + k as u64);
        let dev = |v: &[f32]| Tensor::from_slice(&ctx, v, shape).unwrap();
        let (x_t_d, cond_d, uncond_d) = (dev(&x_t), dev(&cond), dev(&uncond));
        let (seed, offset) = (7 + k as u32, 3 * k as u32);
        let z = reference::normal(n, seed, offset);
        let given = rand_vec(n, 60 + k as u64);
        let given_d = dev(&given);
        for scale in [None, Some(0.0f32), Some(2.5)] {
            let x0_ref = match scale {
                None => f64s(&cond),
                Some(s) => reference::guided(&cond, &uncond, s as f64),
            };
            let guided = scale.map(|s| (&uncond_d, s));
            // DDPM at the first, an early, a middle and the last step.
            for t in [0usize, 1, 500, 999] {
                let coefs = schedule.ddpm_coefs(t);
                let got = sampler_step(
                    &x_t_d,
                    &cond_d,
                    guided,
                    coefs,
                    Noise::Generator { seed, offset },
                )
                .unwrap()
                .to_vec()
                .unwrap();
                let want = reference::ddpm_step(&x_t, &x0_ref, ab, t, &z);
                let what = format!("ddpm {shape:?} t {t} guidance {scale:?}");
                assert_close(&what, &got, &want, STEP_ATOL, STEP_RTOL);
            }
            // DDIM: into the data, a 20-step jump, a one-step jump with η > 0.
            for (t, prev, eta) in [
                (20usize, None, 0.0),
                (999, Some(979usize), 0.0),
                (500, Some(480), 0.0),
                (500, Some(499), 0.5),
            ] {
                let coefs = schedule.ddim_coefs(t, prev, eta);
                let ab_prev = prev.map_or(1.0, |p| ab[p]);
                let got = sampler_step(&x_t_d, &cond_d, guided, coefs, Noise::Given(&given_d))
                    .unwrap()
                    .to_vec()
                    .unwrap();
                let want = reference::ddim_step(&x_t, &x0_ref, ab[t], ab_prev, eta, &f64s(&given));
                let what = format!("ddim {shape:?} t {t} -> {prev:?} eta {eta} guidance {scale:?}");
                assert_close(&what, &got, &want, STEP_ATOL, STEP_RTOL);
            }
        }
        // Guidance 0 is the unconditional x0 exactly: u + 0 (c - u) = u.
        let coefs = schedule.ddpm_coefs(300);
        let noise = Noise::Generator { seed, offset };
        let s0 = sampler_step(&x_t_d, &cond_d, Some((&uncond_d, 0.0)), coefs, noise)
            .unwrap()
            .to_vec()
            .unwrap();
        let u = sampler_step(&x_t_d, &uncond_d, None, coefs, noise)
            .unwrap()
            .to_vec()
            .unwrap();
        assert_eq!(
            s0, u,
            "{shape:?}: guidance 0 must equal the unconditional step"
        );
    }
}

#[test]
fn the_schedule_matches_the_reference_schedule() {
    let schedule = NoiseSchedule::cosine(1000).unwrap();
    let want = reference::cosine_alphas_cumprod(1000, 0.008, 0.999);
    for (t, (&a, &b)) in schedule.alphas_cumprod.iter().zip(&want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-12 * b.max(1e-300) + 1e-15,
            "t {t}: {a} vs {b}"
        );
    }
}

#[test]
fn bad_operands_are_refused() {
    let ctx = ctx();
    let schedule = NoiseSchedule::cosine(10).unwrap();
    let table = schedule.q_table(&ctx).unwrap();
    let x0 = Tensor::zeros(&ctx, &[3, 4]);
    let t2 = Tensor::from_u32(&ctx, &[0, 1], &[2]).unwrap();
    let gen = Noise::Generator { seed: 0, offset: 0 };
    assert!(q_sample(&x0, &t2, &table, gen).is_err());
    let t_f32 = Tensor::zeros(&ctx, &[3]);
    assert!(q_sample(&x0, &t_f32, &table, gen).is_err());
    let short = Tensor::zeros(&ctx, &[11]);
    let t3 = Tensor::from_u32(&ctx, &[0, 1, 2], &[3]).unwrap();
    assert!(q_sample(&x0, &t3, &table, Noise::Given(&short)).is_err());
    let other = Tensor::zeros(&ctx, &[4, 3]);
    let coefs = schedule.ddpm_coefs(5);
    assert!(sampler_step(&x0, &other, None, coefs, gen).is_err());
    assert!(sampler_step(&x0, &x0, Some((&other, 2.0)), coefs, gen).is_err());
}
