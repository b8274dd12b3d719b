//! Bench cases of the models: training steps of every stage at the small
//! preset (B 32, T 30) and of InterCode / InterPred at the paper preset
//! (D 512, K 512, Q 6, but B 32 rather than 512: enough for a timing), plus
//! the prediction latency of LatentAct and HCTFormer, and the diffusion
//! models' (HCTDiff, LatentAct-Diff) training steps and 50-step sampling at
//! both presets. Inputs are a
//! synthetic batch built in memory (random features, a contact band from
//! frame 1 on, so every code path runs).

use std::sync::Arc;

use crate::data::{ClipBatch, ClipLabels, FeatureDims};
use crate::nn::{DeviceRng, HostRng, Mode};
use crate::ops::BenchCase;
use crate::optim::{AdamW, AdamWConfig};
use crate::runtime::{Context, Result};

use super::contact_module::GridRange;
use super::hctdiff::HctDiff;
use super::hctformer::HctFormer;
use super::indexer::{IndexerNet, IndexerStage};
use super::intercode::InterCode;
use super::interpred::{CodeDecoding, InterPredNet, InterPredStage, LatentActPredictor};
use super::latentact_diff::LatentActDiff;
use super::{Conditioning, Predict, Preset, Setting, Stage, Variant};

/// A batch of `b` synthetic clips of `t` frames.
pub fn synthetic_batch(b: usize, t: usize, seed: u64) -> ClipBatch {
    let dims = FeatureDims::default();
    let mut rng = HostRng::new(seed);
    let mut contacts = vec![0.0; b * t * dims.vertices];
    let mut points = vec![0.0; b * t * 3];
    for c in 0..b {
        for f in 1..t {
            let row = (c * t + f) * dims.vertices;
            for v in (c * 7) % 600..(c * 7) % 600 + 100 {
                contacts[row + v] = 1.0;
            }
            let p = &mut points[(c * t + f) * 3..(c * t + f) * 3 + 3];
            p.copy_from_slice(&[0.01 * c as f32, 0.002 * f as f32, 0.4]);
        }
    }
    ClipBatch {
        clips: (0..b as u32).collect(),
        frames: t,
        dims,
        trajectory: rng.normal_vec(b * t * dims.pose, 0.5),
        raw_trajectory: None,
        contact_known: crate::data::batch::known_contacts(&contacts, dims.vertices),
        contacts,
        contact_points: points,
        image_features: rng.normal_vec(b * dims.image, 1.0),
        image_features_nohand: rng.normal_vec(b * dims.image, 1.0),
        goal_features: rng.normal_vec(b * dims.image, 1.0),
        goal_features_nohand: rng.normal_vec(b * dims.image, 1.0),
        text_features: rng.normal_vec(b * dims.text, 1.0),
        labels: vec![ClipLabels::default(); b],
        hand_visible: vec![true; b],
        frame_features: Vec::new(),
    }
}

fn range() -> GridRange {
    GridRange {
        min: [0.0, 0.0, 0.35],
        max: [0.35, 0.06, 0.45],
    }
}

fn adamw() -> AdamW {
    AdamW::new(AdamWConfig {
        lr: 3e-4,
        ..AdamWConfig::default()
    })
}

/// An InterCode whose codebook one training step has initialised.
fn trained_intercode(ctx: &Arc<Context>, preset: &Preset, batch: &ClipBatch) -> Result<InterCode> {
    let mut m = InterCode::new(ctx, preset, batch.dims, range(), 1)?;
    m.train_step(batch, &mut adamw(), 3e-4, &mut Mode::train(1))?;
    Ok(m)
}

type Run = Box<dyn FnMut() -> Result<()>>;

/// A case whose model is built on its first run (the warm-up), so listing
/// or filtering the cases costs nothing.
fn lazy(
    name: String,
    shape: Vec<usize>,
    make: impl FnOnce() -> Result<Run> + 'static,
) -> BenchCase {
    let mut make = Some(make);
    let mut run: Option<Run> = None;
    BenchCase {
        name,
        shape,
        flops: None,
        bytes: None,
        run: Box::new(move || {
            if run.is_none() {
                run = Some((make.take().expect("built once"))()?);
            }
            (run.as_mut().expect("built"))()
        }),
    }
}

fn step_run(mut stage: Box<dyn Stage>, batch: ClipBatch) -> Run {
    let mut opt = adamw();
    let mut mode = Mode::train(3);
    Box::new(move || {
        stage
            .train_step(&batch, &mut opt, 3e-4, &mut mode)
            .map(|_| ())
    })
}

fn predict_run(mut p: Box<dyn Predict>, batch: ClipBatch) -> Run {
    let cond = Conditioning {
        setting: Setting::Interp,
        variant: Variant::Hand,
        stochastic: false,
    };
    Box::new(move || p.predict(&batch, cond).map(|_| ()))
}

/// Training-step and prediction cases; `shape` is [B, T, D, K, Q].
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    let (b, t) = (32, 30);
    for preset in [Preset::small(), Preset::paper()] {
        let shape = vec![
            b,
            t,
            preset.d_model,
            preset.codebook_size,
            preset.quantizers,
        ];
        let tag = preset.name.clone();
        let small = preset.name == "small";
        let mk = |kind: &'static str| {
            let (ctx, preset) = (ctx.clone(), preset.clone());
            lazy(format!("model/{kind} {tag}"), shape.clone(), move || {
                let batch = synthetic_batch(b, t, 7);
                let dims = batch.dims;
                let (c, p) = (&ctx, &preset);
                Ok(match kind {
                    "intercode_step" => {
                        step_run(Box::new(InterCode::new(c, p, dims, range(), 1)?), batch)
                    }
                    "indexer_step" => step_run(
                        Box::new(IndexerStage {
                            net: IndexerNet::new(c, p, dims, range(), 2)?,
                            intercode: trained_intercode(c, p, &batch)?,
                        }),
                        batch,
                    ),
                    "interpred_step" => step_run(
                        Box::new(InterPredStage {
                            net: InterPredNet::new(c, p, dims, range(), 3)?,
                            intercode: trained_intercode(c, p, &batch)?,
                        }),
                        batch,
                    ),
                    "hctformer_step" => {
                        step_run(Box::new(HctFormer::new(c, p, dims, range(), 4)?), batch)
                    }
                    "hctdiff_step" => {
                        step_run(Box::new(HctDiff::new(c, p, dims, range(), 5)?), batch)
                    }
                    // The sampler's default: DDIM-50 at guidance 2.5, so 100
                    // denoiser passes (conditioned and unconditioned).
                    "hctdiff_sample" => {
                        predict_run(Box::new(HctDiff::new(c, p, dims, range(), 5)?), batch)
                    }
                    "latentact_diff_step" => {
                        let intercode = trained_intercode(c, p, &batch)?;
                        let m = LatentActDiff::new(c, p, dims, range(), intercode, 6)?;
                        step_run(Box::new(m), batch)
                    }
                    "latentact_diff_sample" => {
                        let intercode = trained_intercode(c, p, &batch)?;
                        let m = LatentActDiff::new(c, p, dims, range(), intercode, 6)?;
                        predict_run(Box::new(m), batch)
                    }
                    "latentact_predict" => predict_run(
                        Box::new(LatentActPredictor {
                            intercode: trained_intercode(c, p, &batch)?,
                            indexer: IndexerNet::new(c, p, dims, range(), 2)?,
                            interpred: InterPredNet::new(c, p, dims, range(), 3)?,
                            rng: DeviceRng::new(1),
                            decoding: CodeDecoding::Argmax,
                        }),
                        batch,
                    ),
                    _ => predict_run(Box::new(HctFormer::new(c, p, dims, range(), 4)?), batch),
                })
            })
        };
        cases.push(mk("intercode_step"));
        cases.push(mk("interpred_step"));
        cases.push(mk("latentact_predict"));
        // Issue 12's diffusion benches: the denoisers' training steps and
        // 50-step sampling, at both presets.
        cases.push(mk("hctdiff_step"));
        cases.push(mk("hctdiff_sample"));
        cases.push(mk("latentact_diff_step"));
        cases.push(mk("latentact_diff_sample"));
        if small {
            cases.push(mk("indexer_step"));
            cases.push(mk("hctformer_step"));
            cases.push(mk("hctformer_predict"));
        }
    }
    Ok(cases)
}
