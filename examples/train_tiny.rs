//! Training through the library API alone (no CLI code): synthesises a tiny
//! dataset with the bundled procedural hand, trains InterCode at the tiny
//! preset with AdamW, prints the loss every few steps, checks it fell, saves
//! a checkpoint, reloads it into a freshly built model and checks that the
//! reloaded model's evaluation loss equals the trained one. Exits nonzero
//! when any check fails.
//!
//! cargo run --release --example train_tiny [-- STEPS]   (default 40)
//! (`tests/train_tiny_example.rs` runs it in `cargo test`.)

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use latentact::checkpoint::{self, CheckpointInfo, Storage};
use latentact::mano::procedural::right_hand;
use latentact::model::registry::{build_stage, Checkpoints, ModelKind};
use latentact::model::{Preset, Stage};
use latentact::nn::Mode;
use latentact::optim::{AdamW, AdamWConfig};
use latentact::synth::{synthesize, SynthConfig};
use latentact::Context;

const USAGE: &str = "usage: train_tiny [STEPS]   (STEPS: 8..=100000, default 40)";

#[allow(dead_code)] // the test includes this file and calls `run` itself
fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps = match parse_steps(&args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("train_tiny: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match run(steps) {
        Ok(r) => {
            println!(
                "train_tiny: loss {:.4} -> {:.4}; reloaded eval loss {:.6} equals the trained one",
                r.first, r.last, r.eval
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("train_tiny: {e}");
            ExitCode::FAILURE
        }
    }
}

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// Training steps from the command line: none (the default) or one number.
pub fn parse_steps(args: &[String]) -> std::result::Result<usize, String> {
    match args {
        [] => Ok(40),
        [s] => match s.parse::<usize>() {
            // Fewer than 8 steps leaves no room for the 4-step means compared.
            Ok(n) if (8..=100_000).contains(&n) => Ok(n),
            _ => Err(format!(
                "STEPS must be a whole number from 8 to 100000, not {s:?}"
            )),
        },
        _ => Err(format!("expected at most one argument, got {}", args.len())),
    }
}

/// What a run measured.
#[derive(Debug)]
pub struct Report {
    /// Mean train loss of the first and of the last 4 steps.
    pub first: f32,
    pub last: f32,
    /// Evaluation loss of the trained (and of the reloaded) model.
    pub eval: f32,
}

/// A temporary directory removed on drop, also when a check fails.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Trains for `steps` steps and runs every check.
pub fn run(steps: usize) -> Result<Report> {
    let ctx = Context::shared()?;
    let preset = Preset::tiny();
    // Process id and a nanosecond stamp: two runs at once never share a dir.
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .subsec_nanos();
    let tmp = TempDir(std::env::temp_dir().join(format!(
        "latentact-train-tiny-{}-{stamp}",
        std::process::id()
    )));
    std::fs::create_dir_all(&tmp.0)?;

    // 1. A tiny synthetic dataset: 20 clips of the preset's 8 frames.
    let data_dir = tmp.0.join("data");
    let config = SynthConfig {
        clips: 20,
        frames: preset.frames,
        seed: 7,
        ..SynthConfig::default()
    };
    synthesize(&ctx, &right_hand(), &config, &data_dir, &mut |_| {})?;
    let data = latentact::data::Dataset::open(&data_dir)?;
    // The first 16 clips train, the last 4 are the evaluation batch.
    let train_clips: Vec<u32> = (0..16).collect();
    let eval_clips: Vec<u32> = (16..20).collect();
    let train_batch = data.batch(&train_clips);
    let eval_batch = data.batch(&eval_clips);
    println!(
        "train_tiny: {} clips of {} frames in {}; adapter {}",
        data.len(),
        preset.frames,
        data_dir.display(),
        ctx.adapter_name()
    );

    // 2. InterCode at the tiny preset, as `latentact train` builds it: the
    //    normaliser and the voxel grid's range are fitted on the train clips.
    let none = Checkpoints::default();
    let build = |seed| {
        build_stage(
            &ctx,
            ModelKind::InterCode,
            &preset,
            &data,
            &train_clips,
            &none,
            seed,
        )
    };
    let mut model = build(1)?;
    let lr = 1e-3;
    let mut opt = AdamW::new(AdamWConfig {
        lr,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(11);
    let mut losses = Vec::with_capacity(steps);
    let every = (steps / 8).max(1);
    for step in 1..=steps {
        let r = model.train_step(&train_batch, &mut opt, lr, &mut mode)?;
        if !r.total.is_finite() {
            return Err(format!("step {step}: loss is {} ({r:?})", r.total).into());
        }
        losses.push(r.total);
        if step % every == 0 || step == 1 {
            println!("step {step:>4}  loss {:.4}", r.total);
        }
    }

    // 3. The loss fell: compare 4-step means, as one step can be noisy
    //    (every loss was checked finite above, so no NaN reaches this).
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (first, last) = (mean(&losses[..4]), mean(&losses[steps - 4..]));
    if last >= 0.8 * first {
        return Err(format!(
            "the train loss did not fall by 20%: mean of the first 4 steps {first:.4}, of the \
             last 4 {last:.4}"
        )
        .into());
    }

    // 4. Save parameters and optimiser state, then reload into a fresh model
    //    built with another seed, so equal losses mean the load worked.
    let want = model.eval_loss(&eval_batch)?;
    let path = tmp.0.join("intercode.safetensors");
    save(model.as_ref(), &opt, steps, &path)?;
    let mut fresh = build(99)?;
    let mut fresh_opt = AdamW::new(AdamWConfig::default());
    let info = checkpoint::load_model(
        &path,
        &fresh.params().tensors,
        Some(&mut fresh_opt),
        "intercode",
    )?;
    if info.step != steps as u64 || fresh_opt.step != opt.step {
        return Err(format!(
            "reloaded step {} / optimiser step {}, saved {steps} / {}",
            info.step, fresh_opt.step, opt.step
        )
        .into());
    }
    let got = fresh.eval_loss(&eval_batch)?;
    if got != want {
        return Err(format!(
            "the reloaded model's eval loss differs:\n  trained  {want:?}\n  reloaded {got:?}"
        )
        .into());
    }
    println!(
        "train_tiny: saved and reloaded {} ({} tensors); eval loss {:.6}",
        path.display(),
        fresh.params().tensors.len(),
        got.total
    );
    Ok(Report {
        first,
        last,
        eval: got.total,
    })
}

fn save(model: &dyn Stage, opt: &AdamW, steps: usize, path: &Path) -> Result<()> {
    let info = CheckpointInfo {
        step: steps as u64,
        extra: [("model", model.name()), ("preset", "tiny")]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
        ..CheckpointInfo::default()
    };
    checkpoint::save(
        path,
        &model.params().tensors,
        Some(opt),
        &info,
        Storage::F32,
    )?;
    Ok(())
}
