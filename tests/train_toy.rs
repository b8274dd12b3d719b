//! End to end on the tape: a one-layer transformer learns a toy sequence
//! task with AdamW, and a checkpoint taken mid-way resumes to exactly the
//! parameters of training straight through.
//!
//! Task: x is a sequence of 8 vectors in [-1, 1)^4 and the target at each
//! position is x_t + mean_s x_s. A model without attention can at best
//! predict x_t, leaving the variance of the mean, 1/24 ≈ 0.042, as its MSE;
//! the test asks for 0.01, which needs attention to work forward and back.

mod common;

use std::collections::BTreeMap;

use common::{ctx, rand_vec};
use latentact::autograd::{loss, Tape};
use latentact::checkpoint::{self, CheckpointInfo, Storage};
use latentact::nn::{Bound, HostRng, Linear, Mode, ParamStore, TransformerEncoderLayer};
use latentact::optim::{AdamW, AdamWConfig};
use latentact::Tensor;

const T: usize = 8;
const F: usize = 4;
const D: usize = 32;
const BATCH: usize = 16;

struct Toy {
    params: ParamStore,
    embed: Linear,
    layer: TransformerEncoderLayer,
    head: Linear,
}

impl Toy {
    fn new(seed: u64, dropout: f32) -> Toy {
        let ctx = ctx();
        let mut params = ParamStore::new();
        let mut rng = HostRng::new(seed);
        let embed = Linear::new(&ctx, &mut params, &mut rng, "embed", F, D, true).unwrap();
        let layer = TransformerEncoderLayer::new(
            &ctx,
            &mut params,
            &mut rng,
            "encoder.layers.0",
            D,
            1,
            2 * D,
            dropout,
        )
        .unwrap();
        let head = Linear::new(&ctx, &mut params, &mut rng, "head", D, F, true).unwrap();
        Toy {
            params,
            embed,
            layer,
            head,
        }
    }

    fn forward(
        &self,
        p: &Bound,
        x: &latentact::autograd::Var,
        mode: &mut Mode,
    ) -> latentact::autograd::Var {
        let h = self.embed.forward(p, x).unwrap();
        let h = self.layer.forward(p, &h, None, mode).unwrap();
        self.head.forward(p, &h).unwrap()
    }
}

/// Batch `step` of the fixed synthetic data: inputs and targets [BATCH, T, F].
fn batch(step: usize) -> (Vec<f32>, Vec<f32>) {
    let x = rand_vec(BATCH * T * F, 1000 + (step % 8) as u64);
    let mut y = x.clone();
    for b in 0..BATCH {
        for f in 0..F {
            let mean: f32 = (0..T).map(|t| x[(b * T + t) * F + f]).sum::<f32>() / T as f32;
            for t in 0..T {
                y[(b * T + t) * F + f] += mean;
            }
        }
    }
    (x, y)
}

/// One training step; returns the loss.
fn step(model: &Toy, opt: &mut AdamW, mode: &mut Mode, i: usize) -> f32 {
    let ctx = ctx();
    let (x, y) = batch(i);
    let tape = Tape::new();
    let p = model.params.bind(&tape);
    let xv = tape.constant(Tensor::from_slice(&ctx, &x, &[BATCH, T, F]).unwrap());
    let target = Tensor::from_slice(&ctx, &y, &[BATCH, T, F]).unwrap();
    let pred = model.forward(&p, &xv, mode);
    let l = loss::mse(&pred, &target).unwrap();
    let grads = tape.backward(&l).unwrap();
    let lr = opt.config.lr;
    opt.update(&p.grads_for_update(&grads), lr).unwrap();
    l.value.item().unwrap()
}

fn config() -> AdamWConfig {
    AdamWConfig {
        lr: 3e-3,
        beta1: 0.9,
        beta2: 0.99,
        eps: 1e-8,
        weight_decay: 0.0,
        max_grad_norm: Some(1.0),
    }
}

#[test]
fn transformer_learns_the_toy_task() {
    let model = Toy::new(7, 0.0);
    let mut opt = AdamW::new(config());
    let mut mode = Mode::train(1);
    let first = step(&model, &mut opt, &mut mode, 0);
    let mut last = first;
    let mut steps = 1;
    for i in 1..400 {
        last = step(&model, &mut opt, &mut mode, i);
        steps += 1;
        if i > 50 && last < 0.005 {
            break;
        }
    }
    eprintln!("toy task: loss {first:.4} -> {last:.5} in {steps} steps");
    assert!(
        first > 0.2,
        "initial loss {first} should be near the target variance (~0.375)"
    );
    assert!(
        last < 0.01,
        "loss {first} -> {last}: should fall below 0.01 (attention-free models plateau at ~0.042)"
    );
}

fn snapshot(p: &ParamStore) -> BTreeMap<String, Vec<f32>> {
    p.tensors
        .iter()
        .map(|(n, t)| (n.clone(), t.to_vec().unwrap()))
        .collect()
}

#[test]
fn checkpoint_resume_matches_training_straight_through() {
    let dir = std::env::temp_dir().join(format!("latentact-toy-{}", std::process::id()));
    let path = dir.join("mid.safetensors");
    // Straight through: 12 steps with dropout, so the RNG state matters.
    let straight = Toy::new(3, 0.1);
    let mut opt = AdamW::new(config());
    let mut mode = Mode::train(5);
    for i in 0..12 {
        step(&straight, &mut opt, &mut mode, i);
    }

    // Interrupted: 6 steps, checkpoint, a fresh model and optimiser, 6 more.
    let first = Toy::new(3, 0.1);
    let mut opt1 = AdamW::new(config());
    let mut mode1 = Mode::train(5);
    for i in 0..6 {
        step(&first, &mut opt1, &mut mode1, i);
    }
    let info = CheckpointInfo {
        step: 6,
        rng: mode1.rng.state,
        extra: Default::default(),
    };
    checkpoint::save(
        &path,
        &first.params.tensors,
        Some(&opt1),
        &info,
        Storage::F32,
    )
    .unwrap();
    drop(first);

    let resumed = Toy::new(99, 0.1); // different init: everything must come from the file
    let mut opt2 = AdamW::new(config());
    let loaded = checkpoint::load(&path, &resumed.params.tensors, Some(&mut opt2)).unwrap();
    let mut mode2 = Mode::train(0);
    mode2.rng.state = loaded.rng;
    for i in loaded.step as usize..12 {
        step(&resumed, &mut opt2, &mut mode2, i);
    }
    assert_eq!(opt2.step, 12);
    let (a, b) = (snapshot(&straight.params), snapshot(&resumed.params));
    for (name, va) in &a {
        assert_eq!(va, &b[name], "parameter {name} differs after resuming");
    }
}
