//! The diffusion core learns a toy conditional 2-D mixture, end to end on
//! the device: a small MLP denoiser (timestep embedding, condition dropout,
//! x0 prediction) is trained with AdamW, then sampled with DDIM and DDPM.
//!
//! The data: four Gaussian modes (std 0.1) on the unit circle at 45°, 135°,
//! 225° and 315°, equally likely. The condition is the one-hot of the half
//! the mode lies in: upper (modes 0, 1) or lower (modes 2, 3). With guidance
//! scale 1 the samples must fall in the conditioned half's two modes, half
//! each; with scale 0 (the unconditional model, learnt from the dropped
//! conditions) in all four, a quarter each. The energy distance to true
//! samples measures the rest of the shape (the spread around each mode).
//!
//! One model is trained per test binary and shared by the tests. Measured on
//! lavapipe (deterministic there, run to run), 1200 steps in 25 s beside a
//! training benchmark on 2 cores, loss 0.516 -> 0.163:
//! - DDIM-50, guidance 1, 200 samples per half: upper modes 0.445 / 0.550
//!   (0.5% off-mode, energy distance 0.026), lower 0.515 / 0.475 (1.0%,
//!   0.032), none in the other half (energy distance to it 1.9);
//! - DDIM-50, guidance 0, 400 samples: 0.217 / 0.273 / 0.265 / 0.190 (5.5%
//!   off-mode, energy distance 0.010), bit-identical to the unconditional
//!   model;
//! - DDPM-1000, guidance 1, 50 upper-half samples: 0.36 / 0.64, none off.

mod common;

use std::sync::{Arc, OnceLock};
use std::time::Instant;

use common::ctx;
use latentact::autograd::{elementwise as ag, Tape, Var};
use latentact::diffusion::{
    noised, sample, x0_loss, CondDropout, Denoiser, Method, NoiseSchedule, SamplerConfig,
    TimestepEmbedder,
};
use latentact::nn::{Bound, DeviceRng, HostRng, Linear, Mode, ParamStore};
use latentact::ops::elementwise::Unary;
use latentact::optim::{AdamW, AdamWConfig};
use latentact::{Context, Result, Tensor};

const HIDDEN: usize = 128;
const STD: f64 = 0.1;
const BATCH: usize = 256;
const TRAIN_STEPS: usize = 1200;
/// Samples per evaluation (half per condition where conditioned).
const SAMPLES: usize = 400;
/// A sample within this distance of a mode centre counts for that mode
/// (5 standard deviations; the modes are 1.41 apart).
const ON_MODE: f64 = 0.5;
/// Guidance 1, per half (200 samples each): each of the half's modes within
/// this of 1/2, the other half's below 0.03, the share near no mode and the
/// energy distance to 200 true samples below these. For scale, at 200
/// against 200 samples the energy distance of the truth to itself is -0.003
/// ± 0.003, of mode weights 0.4 / 0.6 0.02 ± 0.02, 0.3 / 0.7 0.09 ± 0.04,
/// and of the other half's modes about 1.
const COND_MODE_TOL: f64 = 0.15;
const COND_OFF_MODE: f64 = 0.08;
const COND_ENERGY: f64 = 0.06;
/// Guidance 0 (400 samples): each mode within this of 1/4, and the bounds
/// as above (truth to itself at 400: 0.001 ± 0.007).
const UNCOND_MODE_TOL: f64 = 0.1;
const UNCOND_OFF_MODE: f64 = 0.15;
const UNCOND_ENERGY: f64 = 0.04;

fn mode_centre(m: usize) -> [f64; 2] {
    let a = std::f64::consts::FRAC_PI_4 * (2 * m + 1) as f64;
    [a.cos(), a.sin()]
}

/// `n` points of the mixture with their modes; `half` picks the upper
/// (Some(0)) or lower (Some(1)) half's modes only.
fn draw(rng: &mut HostRng, n: usize, half: Option<usize>) -> (Vec<f32>, Vec<usize>) {
    let mut x = Vec::with_capacity(2 * n);
    let mut modes = Vec::with_capacity(n);
    for _ in 0..n {
        let m = match half {
            None => (rng.next_u64() % 4) as usize,
            Some(h) => 2 * h + (rng.next_u64() % 2) as usize,
        };
        let c = mode_centre(m);
        x.push((c[0] + STD * rng.normal()) as f32);
        x.push((c[1] + STD * rng.normal()) as f32);
        modes.push(m);
    }
    (x, modes)
}

/// The one-hot condition [n, 2] of the halves.
fn one_hot(halves: &[usize]) -> Vec<f32> {
    halves
        .iter()
        .flat_map(|&h| if h == 0 { [1.0, 0.0] } else { [0.0, 1.0] })
        .collect()
}

/// h = silu(W_x x_t + emb(t) + W_c c); h = silu(W h); x0 = W_o h (MDM adds
/// the condition's embedding to the timestep's). W_c has no bias, so the
/// null (zero) condition contributes nothing.
struct Toy {
    params: ParamStore,
    embed_t: TimestepEmbedder,
    input: Linear,
    cond: Linear,
    hidden: [Linear; 2],
    out: Linear,
}

impl Toy {
    fn new(ctx: &Arc<Context>, schedule: &NoiseSchedule) -> Toy {
        let mut params = ParamStore::new();
        let mut rng = HostRng::new(5);
        let p = &mut params;
        let embed_t =
            TimestepEmbedder::new(ctx, p, &mut rng, "embed_timestep", HIDDEN, schedule.steps())
                .unwrap();
        let input = Linear::new(ctx, p, &mut rng, "input", 2, HIDDEN, true).unwrap();
        let cond = Linear::new(ctx, p, &mut rng, "embed_cond", 2, HIDDEN, false).unwrap();
        let hidden = ["hidden.0", "hidden.1"]
            .map(|name| Linear::new(ctx, p, &mut rng, name, HIDDEN, HIDDEN, true).unwrap());
        let out = Linear::new(ctx, p, &mut rng, "output", HIDDEN, 2, true).unwrap();
        Toy {
            params,
            embed_t,
            input,
            cond,
            hidden,
            out,
        }
    }
}

impl Denoiser for Toy {
    fn params(&self) -> &ParamStore {
        &self.params
    }

    fn predict_x0(
        &self,
        p: &Bound,
        x_t: &Var,
        t: &Tensor,
        cond: Option<&Var>,
        _mode: &mut Mode,
    ) -> Result<Var> {
        let mut h = ag::add(&self.input.forward(p, x_t)?, &self.embed_t.forward(p, t)?)?;
        if let Some(c) = cond {
            h = ag::add(&h, &self.cond.forward(p, c)?)?;
        }
        let mut h = ag::unary(&h, Unary::Silu)?;
        for layer in &self.hidden {
            h = ag::unary(&layer.forward(p, &h)?, Unary::Silu)?;
        }
        self.out.forward(p, &h)
    }
}

struct Trained {
    toy: Toy,
    schedule: NoiseSchedule,
    train_s: f64,
    first_loss: f32,
    last_loss: f32,
}

fn train() -> Trained {
    let ctx = ctx();
    let schedule = NoiseSchedule::cosine(1000).unwrap();
    let table = schedule.q_table(&ctx).unwrap();
    let toy = Toy::new(&ctx, &schedule);
    let mut opt = AdamW::new(AdamWConfig {
        lr: 3e-3,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
        max_grad_norm: Some(1.0),
    });
    // MDM drops 10%; this short run gives the unconditional model twice that
    // (at 0.1 it reached 0.177 on one mode and 8.7% off-mode).
    let dropout = CondDropout { p: 0.2 };
    let mut data = HostRng::new(1);
    let mut mode = Mode::train(2);
    let (mut first_loss, mut last_loss) = (0.0, 0.0);
    let start = Instant::now();
    for step in 0..TRAIN_STEPS {
        let (x0, modes) = draw(&mut data, BATCH, None);
        let halves: Vec<usize> = modes.iter().map(|m| m / 2).collect();
        let x0 = Tensor::from_slice(&ctx, &x0, &[BATCH, 2]).unwrap();
        let cond = Tensor::from_slice(&ctx, &one_hot(&halves), &[BATCH, 2]).unwrap();
        let batch = noised(&schedule, &table, &x0, &mut data, &mut mode.rng).unwrap();
        let tape = Tape::new();
        let p = toy.params.bind(&tape);
        let c = dropout.apply(&tape.constant(cond), &mut mode).unwrap();
        let pred = toy
            .predict_x0(&p, &tape.constant(batch.x_t), &batch.t, Some(&c), &mut mode)
            .unwrap();
        let loss = x0_loss(&pred, &x0).unwrap();
        let grads = tape.backward(&loss).unwrap();
        // A linear decay to a tenth over the run.
        let lr = opt.config.lr * (1.0 - 0.9 * step as f64 / TRAIN_STEPS as f64);
        opt.update(&p.grads_for_update(&grads), lr).unwrap();
        if step == 0 || step + 1 == TRAIN_STEPS {
            let l = loss.value.item().unwrap();
            if step == 0 {
                first_loss = l;
            }
            last_loss = l;
        }
    }
    Trained {
        toy,
        schedule,
        train_s: start.elapsed().as_secs_f64(),
        first_loss,
        last_loss,
    }
}

fn trained() -> &'static Trained {
    static MODEL: OnceLock<Trained> = OnceLock::new();
    MODEL.get_or_init(train)
}

/// Samples [n, 2] under the given halves (None: unconditional).
fn draw_samples(
    model: &Trained,
    halves: Option<&[usize]>,
    n: usize,
    config: &SamplerConfig,
    seed: u32,
) -> Vec<f32> {
    let ctx = ctx();
    let cond = halves.map(|h| Tensor::from_slice(&ctx, &one_hot(h), &[n, 2]).unwrap());
    sample(
        &ctx,
        &model.toy,
        &model.schedule,
        &[n, 2],
        cond.as_ref(),
        config,
        &mut DeviceRng::new(seed),
    )
    .unwrap()
    .to_vec()
    .unwrap()
}

/// Per mode, the fraction of the samples within ON_MODE of its centre; and
/// the fraction near none.
fn mode_frequencies(x: &[f32]) -> ([f64; 4], f64) {
    let n = x.len() / 2;
    let mut counts = [0usize; 4];
    let mut off = 0;
    for p in x.chunks(2) {
        let near = (0..4).find(|&m| {
            let c = mode_centre(m);
            ((p[0] as f64 - c[0]).powi(2) + (p[1] as f64 - c[1]).powi(2)).sqrt() < ON_MODE
        });
        match near {
            Some(m) => counts[m] += 1,
            None => off += 1,
        }
    }
    (counts.map(|c| c as f64 / n as f64), off as f64 / n as f64)
}

/// The energy distance 2 E|X - Y| - E|X - X'| - E|Y - Y'| between two 2-D
/// sample sets (within-set means over distinct pairs).
fn energy_distance(a: &[f32], b: &[f32]) -> f64 {
    let d = |p: &[f32], q: &[f32]| {
        ((p[0] as f64 - q[0] as f64).powi(2) + (p[1] as f64 - q[1] as f64).powi(2)).sqrt()
    };
    let mean_between = |x: &[f32], y: &[f32]| {
        let mut s = 0.0;
        for p in x.chunks(2) {
            for q in y.chunks(2) {
                s += d(p, q);
            }
        }
        s / ((x.len() / 2) * (y.len() / 2)) as f64
    };
    let mean_within = |x: &[f32]| {
        let n = x.len() / 2;
        mean_between(x, x) * (n * n) as f64 / (n * (n - 1)) as f64
    };
    2.0 * mean_between(a, b) - mean_within(a) - mean_within(b)
}

fn halves_of(n: usize) -> Vec<usize> {
    (0..n).map(|i| i % 2).collect()
}

#[test]
fn conditional_samples_fall_in_the_conditioned_modes() {
    let model = trained();
    eprintln!(
        "toy: trained {TRAIN_STEPS} steps in {:.1} s, loss {:.4} -> {:.4}",
        model.train_s, model.first_loss, model.last_loss
    );
    let halves = halves_of(SAMPLES);
    let config = SamplerConfig {
        guidance: 1.0,
        ..SamplerConfig::default()
    };
    let t = Instant::now();
    let x = draw_samples(model, Some(&halves), SAMPLES, &config, 7);
    eprintln!(
        "toy: DDIM-50 of {SAMPLES} in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    let mut failures = Vec::new();
    for h in 0..2 {
        let mine: Vec<f32> = x
            .chunks(2)
            .zip(&halves)
            .filter(|(_, &hh)| hh == h)
            .flat_map(|(p, _)| p.iter().copied())
            .collect();
        let (freq, off) = mode_frequencies(&mine);
        let truth = draw(&mut HostRng::new(100 + h as u64), SAMPLES / 2, Some(h)).0;
        let other = draw(&mut HostRng::new(150 + h as u64), SAMPLES / 2, Some(1 - h)).0;
        let ed = energy_distance(&mine, &truth);
        let ed_other = energy_distance(&mine, &other);
        eprintln!(
            "toy: s = 1, half {h}: modes {freq:.3?}, off-mode {off:.3}, energy distance {ed:.4} (to the other half {ed_other:.3})"
        );
        let (a, b) = (2 * h, 2 * h + 1);
        for (m, f) in freq.iter().enumerate() {
            if m == a || m == b {
                if (f - 0.5).abs() >= COND_MODE_TOL {
                    failures.push(format!("half {h}: mode {m} frequency {f:.3}"));
                }
            } else if *f >= 0.03 {
                failures.push(format!("half {h}: other half's mode {m} frequency {f:.3}"));
            }
        }
        if off >= COND_OFF_MODE {
            failures.push(format!("half {h}: {off:.3} of the samples near no mode"));
        }
        if ed >= COND_ENERGY || ed_other < 10.0 * COND_ENERGY {
            failures.push(format!(
                "half {h}: energy distance {ed:.4}, to the other half {ed_other:.4}"
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

#[test]
fn guidance_zero_gives_the_unconditional_mixture() {
    let model = trained();
    let halves = halves_of(SAMPLES);
    let config = SamplerConfig {
        guidance: 0.0,
        ..SamplerConfig::default()
    };
    let x = draw_samples(model, Some(&halves), SAMPLES, &config, 8);
    // Exactly the unconditional model: u + 0 (c - u) = u at every step.
    let none = draw_samples(model, None, SAMPLES, &config, 8);
    assert_eq!(x, none, "guidance 0 must sample the unconditional model");
    let (freq, off) = mode_frequencies(&x);
    let truth = draw(&mut HostRng::new(300), SAMPLES, None).0;
    let ed = energy_distance(&x, &truth);
    eprintln!("toy: s = 0: modes {freq:.3?}, off-mode {off:.3}, energy distance {ed:.4}");
    for (m, f) in freq.iter().enumerate() {
        assert!(
            (f - 0.25).abs() < UNCOND_MODE_TOL,
            "mode {m} frequency {f:.3}"
        );
    }
    assert!(
        off < UNCOND_OFF_MODE,
        "{off:.3} of the samples near no mode"
    );
    assert!(ed < UNCOND_ENERGY, "energy distance {ed:.4}");
}

#[test]
fn ddpm_sampling_learns_the_conditional_modes_too() {
    let model = trained();
    let n = 100;
    let halves = halves_of(n);
    let config = SamplerConfig {
        method: Method::Ddpm,
        guidance: 1.0,
    };
    let t = Instant::now();
    let x = draw_samples(model, Some(&halves), n, &config, 9);
    let secs = t.elapsed().as_secs_f64();
    let upper: Vec<f32> = x.chunks(2).step_by(2).flatten().copied().collect();
    let (freq, off) = mode_frequencies(&upper);
    eprintln!(
        "toy: DDPM-1000 of {n} in {secs:.2} s; upper half: modes {freq:.3?}, off-mode {off:.3}"
    );
    assert!(freq[0] + freq[1] > 0.9, "upper half: {freq:?}");
    assert!(freq[0] > 0.25 && freq[1] > 0.25, "upper half: {freq:?}");
}

#[test]
fn sampling_is_reproducible_by_seed() {
    let model = trained();
    let n = 33;
    let halves = halves_of(n);
    for config in [
        SamplerConfig::default(),
        SamplerConfig {
            method: Method::Ddim {
                steps: 20,
                eta: 1.0,
            },
            guidance: 1.0,
        },
    ] {
        let a = draw_samples(model, Some(&halves), n, &config, 21);
        let b = draw_samples(model, Some(&halves), n, &config, 21);
        assert_eq!(a, b, "{config:?}: the same seed must give the same samples");
        let c = draw_samples(model, Some(&halves), n, &config, 22);
        let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
        assert!(
            differ == a.len(),
            "{config:?}: seeds 21 and 22 agree in {} of {}",
            a.len() - differ,
            a.len()
        );
    }
}
