//! The models learn what the data plainly holds (issue 10), at the tiny
//! preset on the toy world of `model_toy`, where a clip's trajectory is a
//! function of its action (named only by the text features) and of a
//! scalar s carried by its image features:
//!
//! - every model overfits one batch of 32 clips to a small evaluation loss;
//! - trained predictions change when the action text or the image changes;
//! - on held-out clips, each trained method beats the per-action train mean
//!   (which cannot know s).
//!
//! These would have caught the unscaled inputs and targets: without
//! `Normalizer` the text (per-dimension std 0.04 against 0.3 for the image
//! in the synthetic world) hardly moves the output.

mod common;
mod model_toy;

use latentact::data::{ClipBatch, Dataset};
use latentact::model::lookup::{LookupKey, MeanLookup};
use latentact::model::normalizer::NormOptions;
use latentact::model::registry::{
    build_predictor, build_stage_with, Checkpoints, Method, ModelKind,
};
use latentact::model::{Conditioning, Predict, Preset, Setting, Stage, Variant};
use latentact::nn::Mode;
use latentact::optim::{AdamW, AdamWConfig};

const LR: f64 = 2e-3;
const OVERFIT_STEPS: usize = 120;
const TRAIN_STEPS: usize = 150;

/// The toy trajectories are not hands: no skinning terms.
fn without_skinning(stage: &mut dyn Stage) {
    if let Some(w) = stage.loss_weights_mut() {
        w.keypoints = 0.0;
    }
}

fn train(stage: &mut dyn Stage, data: &Dataset, clips: &[u32], steps: usize, bs: usize) {
    without_skinning(stage);
    let mut opt = AdamW::new(AdamWConfig {
        lr: LR,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(5);
    let mut step = 0;
    'outer: for epoch in 0.. {
        for batch in data.batches(clips, bs, Some(epoch), true) {
            let r = stage.train_step(&batch, &mut opt, LR, &mut mode).unwrap();
            assert!(r.total.is_finite(), "{} {r:?}", stage.name());
            step += 1;
            if step == steps {
                break 'outer;
            }
        }
    }
}

fn term(r: &latentact::model::StepReport, name: &str) -> f32 {
    r.terms.iter().find(|(n, _)| n == name).unwrap().1
}

fn cond() -> Conditioning {
    Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    }
}

/// Root-mean-square trajectory error of `p` on `batch`.
fn rmse(p: &mut dyn Predict, batch: &ClipBatch) -> f32 {
    let out = p.predict(batch, cond()).unwrap();
    let se: f64 = out
        .trajectory
        .iter()
        .zip(&batch.trajectory)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum();
    (se / out.trajectory.len() as f64).sqrt() as f32
}

/// Mean absolute change of the predicted trajectory between two batches.
fn change(p: &mut dyn Predict, a: &ClipBatch, b: &ClipBatch) -> f32 {
    let x = p.predict(a, cond()).unwrap().trajectory;
    let y = p.predict(b, cond()).unwrap().trajectory;
    x.iter().zip(&y).map(|(u, v)| (u - v).abs()).sum::<f32>() / x.len() as f32
}

/// Each stage fits one batch of 32 clips in 120 steps: its evaluation loss
/// ends far below where it started. The pose term is SmoothL1 in
/// standardised units (the train clips' std is 1 per dimension) and must end
/// below 0.02; the Indexer's cross-entropy starts at about ln 32 = 3.47 and
/// must end below 0.6.
#[test]
fn every_model_overfits_a_batch() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let data = model_toy::dataset("overfit", 32, preset.frames);
    let clips: Vec<u32> = (0..32).collect();
    let batch = data.batch(&clips);
    let dir = data.dir.parent().unwrap().join("overfit-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut deps = Checkpoints::default();
    let build = |kind, deps: &Checkpoints, seed| {
        build_stage_with(
            &ctx,
            kind,
            &preset,
            &data,
            &clips,
            deps,
            seed,
            NormOptions::default(),
        )
        .unwrap()
    };
    for kind in [
        ModelKind::InterCode,
        ModelKind::Indexer,
        ModelKind::InterPred,
        ModelKind::HctFormer,
    ] {
        let mut stage = build(kind, &deps, 1);
        without_skinning(stage.as_mut());
        // InterCode's codebook is initialised by its first training batch.
        if kind == ModelKind::InterCode {
            train(stage.as_mut(), &data, &clips, 1, 32);
        }
        let before = stage.eval_loss(&batch).unwrap();
        // HCTFormer is the official four-layer FeedForward with dropout 0.2:
        // 120 steps left its pose term at 0.0208 (measured), so it gets twice
        // the steps to show the same near-zero fit.
        let steps = if kind == ModelKind::HctFormer {
            2 * OVERFIT_STEPS
        } else {
            OVERFIT_STEPS
        };
        train(stage.as_mut(), &data, &clips, steps, 32);
        let after = stage.eval_loss(&batch).unwrap();
        eprintln!("{}: {before:?} -> {after:?}", stage.name());
        match kind {
            ModelKind::Indexer => {
                let ce = term(&after, "index_ce");
                // Measured on lavapipe: 3.50 -> 0.47 in 120 steps.
                assert!(ce < 0.6, "indexer CE {} -> {ce}", term(&before, "index_ce"));
            }
            _ => {
                let (b, a) = (term(&before, "pose"), term(&after, "pose"));
                assert!(a < 0.02 && a < 0.1 * b, "{} pose {b} -> {a}", stage.name());
            }
        }
        if kind == ModelKind::InterCode {
            deps.intercode = Some(model_toy::save_stage(stage.as_ref(), &dir));
        }
    }
}

/// Trained on 48 clips (150 steps per stage), on 16 held-out clips:
/// HCTFormer and LatentAct beat
/// the per-action train mean, and their predictions move when the text names
/// another action or the image carries another s.
#[test]
fn trained_models_use_text_and_image_and_beat_the_action_mean() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let data = model_toy::dataset("learns", 64, preset.frames);
    let train_clips: Vec<u32> = (0..48).collect();
    let held_out: Vec<u32> = (48..64).collect();
    let test = data.batch(&held_out);
    let dir = data.dir.parent().unwrap().join("learns-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ckpts = Checkpoints::default();
    for (kind, seed) in [
        (ModelKind::InterCode, 1),
        (ModelKind::Indexer, 2),
        (ModelKind::InterPred, 3),
        (ModelKind::HctFormer, 4),
    ] {
        let mut stage = build_stage_with(
            &ctx,
            kind,
            &preset,
            &data,
            &train_clips,
            &ckpts,
            seed,
            NormOptions::default(),
        )
        .unwrap();
        train(stage.as_mut(), &data, &train_clips, TRAIN_STEPS, 16);
        let path = model_toy::save_stage(stage.as_ref(), &dir);
        match kind {
            ModelKind::InterCode => ckpts.intercode = Some(path),
            ModelKind::Indexer => ckpts.indexer = Some(path),
            ModelKind::InterPred => ckpts.interpred = Some(path),
            ModelKind::HctFormer => ckpts.hctformer = Some(path),
            other => unreachable!("{other:?} is not trained here"),
        }
    }

    let mut lookup = MeanLookup::fit(&data, &train_clips, LookupKey::Action).unwrap();
    let floor = rmse(&mut lookup, &test);

    // The same clips with the text of the next action, and with the image of
    // another clip of the same action (another s).
    let mut other_text = test.clone();
    let mut other_image = test.clone();
    let w = test.dims.text;
    let iw = test.dims.image;
    let n = test.len();
    for i in 0..n {
        let j = (0..n)
            .find(|&j| test.labels[j].action != test.labels[i].action)
            .unwrap();
        other_text.text_features[i * w..(i + 1) * w]
            .copy_from_slice(&test.text_features[j * w..(j + 1) * w]);
        let k = (0..n)
            .find(|&k| k != i && test.labels[k].action == test.labels[i].action)
            .unwrap();
        other_image.image_features[i * iw..(i + 1) * iw]
            .copy_from_slice(&test.image_features[k * iw..(k + 1) * iw]);
    }

    for method in [Method::HctFormer, Method::LatentAct] {
        let mut p = build_predictor(&ctx, method, &preset, &data, &ckpts).unwrap();
        let err = rmse(p.as_mut(), &test);
        let by_text = change(p.as_mut(), &test, &other_text);
        let by_image = change(p.as_mut(), &test, &other_image);
        eprintln!(
            "{method:?}: held-out rmse {err} (action mean {floor}); change by text {by_text}, \
             by image {by_image}"
        );
        assert!(err < floor, "{method:?} rmse {err} >= action mean {floor}");
        // Another action's mean trajectory differs by 1/3 on average, but
        // the toy image also identifies the action, so a model that reads
        // both only partly follows a conflicting text (measured on lavapipe:
        // 0.12 HCTFormer, 0.10 LatentAct); another s moves the truth by
        // 0.3·|Δs|·t/T ≈ 0.05 (measured 0.056, 0.052). Held-out RMSE measured
        // 0.054 and 0.069 against the action mean's 0.092.
        assert!(by_text > 0.05, "{method:?} ignores the text: {by_text}");
        assert!(by_image > 0.02, "{method:?} ignores the image: {by_image}");
    }
}
