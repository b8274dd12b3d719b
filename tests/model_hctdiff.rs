//! HCTDiff at the tiny preset through the registry: its loss falls on a toy
//! batch, a checkpoint round trip restores it, the predictor gives finite
//! outputs of the right shapes in all four conditionings, sampling is
//! reproducible by seed, and guidance scale 0 is the unconditional model.
//! Also its structure: MDM's parameters, counted at every preset.

mod common;
mod model_toy;

use std::sync::Arc;

use latentact::checkpoint;
use latentact::data::{ClipBatch, Dataset, FeatureDims};
use latentact::model::contact_module::{GridRange, FEATURES};
use latentact::model::hctdiff::HctDiff;
use latentact::model::registry::{build_predictor, build_stage, Checkpoints, Method, ModelKind};
use latentact::model::{Conditioning, Prediction, Preset, Setting, Stage, Variant};
use latentact::nn::{DeviceRng, Mode};
use latentact::optim::{AdamW, AdamWConfig};
use latentact::Context;

const STEPS: usize = 40;

fn train(stage: &mut dyn Stage, batch: &ClipBatch) -> Vec<f32> {
    let mut opt = AdamW::new(AdamWConfig {
        lr: 1e-3,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(11);
    (0..STEPS)
        .map(|_| {
            let r = stage.train_step(batch, &mut opt, 1e-3, &mut mode).unwrap();
            assert!(r.total.is_finite(), "{r:?}");
            assert!(r.terms.iter().any(|(n, _)| n == "x0"), "{r:?}");
            r.total
        })
        .collect()
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len() as f32
}

fn all_conditions() -> Vec<Conditioning> {
    let mut out = Vec::new();
    for setting in [Setting::Forecast, Setting::Interp] {
        for variant in [Variant::Hand, Variant::NoHand] {
            for stochastic in [false, true] {
                out.push(Conditioning {
                    setting,
                    variant,
                    stochastic,
                });
            }
        }
    }
    out
}

/// The trained checkpoint loaded into a bare `HctDiff` (for `sample`).
fn load(ctx: &Arc<Context>, preset: &Preset, data: &Dataset, path: &std::path::Path) -> HctDiff {
    let range = GridRange::from_points(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &[true, true]).unwrap();
    let m = HctDiff::new(ctx, preset, data.dims(), range, 0).unwrap();
    checkpoint::load(path, &m.store.tensors, None).unwrap();
    m
}

#[test]
fn hctdiff_trains_round_trips_and_samples() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let (n, t) = (16, preset.frames);
    let data = model_toy::dataset("hctdiff", n, t);
    let clips: Vec<u32> = (0..n as u32).collect();
    let batch = data.batch(&clips);
    let dir = data.dir.parent().unwrap().join("hctdiff-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ckpts = Checkpoints::default();

    let mut stage =
        build_stage(&ctx, ModelKind::HctDiff, &preset, &data, &clips, &ckpts, 4).unwrap();
    assert_eq!(stage.name(), "hctdiff");
    let t0 = std::time::Instant::now();
    let l = train(stage.as_mut(), &batch);
    eprintln!("hctdiff {l:?} ({:?} for {STEPS} steps)", t0.elapsed());
    // Every step draws new timesteps and noise, so single steps are noisy:
    // compare 4-step means.
    let (first, last) = (mean(&l[..4]), mean(&l[STEPS - 4..]));
    // Measured (lavapipe, 40 steps): 5.15 -> 2.68.
    assert!(last < 0.6 * first, "hctdiff {first} -> {last}");
    ckpts.hctdiff = Some(model_toy::save_stage(stage.as_ref(), &dir));

    // The validation loss draws fixed timesteps and noise: repeatable.
    let want = stage.eval_loss(&batch).unwrap();
    assert_eq!(stage.eval_loss(&batch).unwrap(), want);
    // Checkpoint round trip: a fresh stage (another seed) loaded from the
    // saved store has the same evaluation loss.
    let mut fresh =
        build_stage(&ctx, ModelKind::HctDiff, &preset, &data, &clips, &ckpts, 99).unwrap();
    assert_ne!(fresh.eval_loss(&batch).unwrap().total, want.total);
    checkpoint::load(
        ckpts.hctdiff.as_ref().unwrap(),
        &fresh.params().tensors,
        None,
    )
    .unwrap();
    assert_eq!(fresh.eval_loss(&batch).unwrap(), want);

    // The predictor: shapes and finite values in every conditioning.
    let mut p = build_predictor(&ctx, Method::HctDiff, &preset, &data, &ckpts).unwrap();
    let det = Conditioning {
        setting: Setting::Interp,
        variant: Variant::Hand,
        stochastic: false,
    };
    let first_det = p.predict(&batch, det).unwrap();
    let first_stochastic = p
        .predict(
            &batch,
            Conditioning {
                stochastic: true,
                ..det
            },
        )
        .unwrap();
    // The stochastic stream starts at the deterministic seed.
    assert_eq!(first_stochastic, first_det);
    let mut outs: Vec<(Conditioning, Prediction)> = Vec::new();
    for cond in all_conditions() {
        let out = p.predict(&batch, cond).unwrap();
        assert_eq!(out.frames, t);
        assert_eq!(out.trajectory.len(), n * t * 70, "{cond:?}");
        assert_eq!(out.contact_logits.len(), n * t * 778);
        assert!(
            out.trajectory
                .iter()
                .chain(&out.contact_logits)
                .all(|v| v.is_finite()),
            "{cond:?}"
        );
        outs.push((cond, out));
    }
    // Deterministic prediction repeats; stochastic draws differ call to call.
    assert_eq!(p.predict(&batch, det).unwrap(), first_det);
    let interp_hand = |s: bool| {
        outs.iter()
            .find(|(c, _)| {
                *c == Conditioning {
                    stochastic: s,
                    ..det
                }
            })
            .unwrap()
            .1
            .clone()
    };
    assert_eq!(interp_hand(false), first_det);
    assert_ne!(interp_hand(true).trajectory, first_det.trajectory);
    // The settings and variants give other conditions, hence other samples.
    let forecast = &outs[0].1;
    assert_ne!(forecast.trajectory, first_det.trajectory);

    sampling_is_seeded_and_guidance_zero_is_unconditional(
        &ctx,
        &preset,
        &data,
        &batch,
        ckpts.hctdiff.as_ref().unwrap(),
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn sampling_is_seeded_and_guidance_zero_is_unconditional(
    ctx: &Arc<Context>,
    preset: &Preset,
    data: &Dataset,
    batch: &ClipBatch,
    path: &std::path::Path,
) {
    let mut m = load(ctx, preset, data, path);
    // Fewer steps keep the test short; nothing below depends on 50.
    m.sampler.method = latentact::diffusion::Method::Ddim {
        steps: 10,
        eta: 0.0,
    };
    let cond = Some(Conditioning {
        setting: Setting::Forecast,
        variant: Variant::NoHand,
        stochastic: false,
    });
    let draw = |m: &HctDiff, cond: Option<Conditioning>, seed: u32| {
        let mut rng = DeviceRng::new(seed);
        let out = m.sample(batch, cond, &mut rng).unwrap();
        assert!(rng.state.offset > 0, "sampling drew nothing");
        out
    };
    let a = draw(&m, cond, 3);
    assert_eq!(
        draw(&m, cond, 3),
        a,
        "the same seed must give the same sample"
    );
    let b = draw(&m, cond, 4);
    assert_ne!(b.trajectory, a.trajectory, "another seed, the same sample");

    let uncond = draw(&m, None, 3);
    assert_ne!(
        uncond.trajectory, a.trajectory,
        "s = 2.5 is the unconditional model"
    );
    m.sampler.guidance = 0.0;
    assert_eq!(
        draw(&m, cond, 3),
        uncond,
        "s = 0 must be the unconditional model"
    );
    // s = 1 is the conditional branch alone: neither of the others.
    m.sampler.guidance = 1.0;
    let conditional = draw(&m, cond, 3);
    assert_ne!(conditional.trajectory, uncond.trajectory);
    assert_ne!(conditional.trajectory, a.trajectory);

    // The diffusion runs on the residual from the action prior: a prior
    // raised by 1 (standardised units) moves the sample by one std of each
    // dim and changes nothing else (the toy's 8 texts leave the fitted
    // prior at zero). The global orientation is left out: its raw value is
    // mapped to a representative rotation.
    let raised = vec![1.0; preset.frames * 70];
    m.store.get("prior.bias").unwrap().write(&raised).unwrap();
    let moved = draw(&m, cond, 3);
    let std = latentact::model::normalizer::Normalizer::read(&m.store)
        .unwrap()
        .trajectory
        .std;
    assert_eq!(moved.contact_logits, conditional.contact_logits);
    for (i, (a, b)) in moved
        .trajectory
        .iter()
        .zip(&conditional.trajectory)
        .enumerate()
    {
        let d = i % 70;
        if d >= 3 {
            let want = std[d];
            assert!(
                (a - b - want).abs() < 1e-4 * (1.0 + want),
                "dim {d}: {} vs {want}",
                a - b
            );
        }
    }
}

/// MDM's parameters, counted by hand from its modules, plus the contact
/// module it shares with HCTFormer (`inputs::joint_features`).
fn expected_count(preset: &Preset, dims: &FeatureDims, contact_module: usize) -> usize {
    let s = preset.hctdiff;
    let (l, f) = (s.latent, s.ffn);
    let x = dims.pose + dims.vertices;
    let joint = dims.image + dims.text + FEATURES;
    let layer = (3 * l * l + 3 * l) + (l * l + l) + (l * f + f) + (f * l + l) + 4 * l;
    let timestep = 2 * (l * l + l);
    let cond = (joint * l + l) + (l * l + l);
    let io = (x * l + l) + (l * x + x);
    s.layers * layer + timestep + cond + io + contact_module
}

#[test]
fn hctdiff_is_mdm_at_every_preset() {
    let ctx = common::ctx();
    let dims = FeatureDims::default();
    let range = GridRange::from_points(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &[true, true]).unwrap();
    for preset in [Preset::tiny(), Preset::small(), Preset::paper()] {
        let m = HctDiff::new(&ctx, &preset, dims, range, 0).unwrap();
        let learned = |k: &str| !m.store.frozen.contains(k);
        let count = |pred: &dyn Fn(&str) -> bool| -> usize {
            m.store
                .tensors
                .iter()
                .filter(|(k, _)| learned(k) && pred(k))
                .map(|(_, v)| v.numel())
                .sum()
        };
        let contact = count(&|k| k.starts_with("contact_module."));
        let all = count(&|_| true);
        let s = preset.hctdiff;
        eprintln!(
            "{}: {} layers, {} heads, latent {}, FFN {}: {all} learned parameters ({contact} in \
             the contact module)",
            preset.name, s.layers, s.heads, s.latent, s.ffn
        );
        assert_eq!(
            all,
            expected_count(&preset, &dims, contact),
            "{}",
            preset.name
        );
        let layers = (0..)
            .take_while(|i| {
                m.store
                    .tensors
                    .contains_key(&format!("seqTransEncoder.layers.{i}.linear1.weight"))
            })
            .count();
        assert_eq!(layers, s.layers);
        assert_eq!(
            m.store
                .get("seqTransEncoder.layers.0.linear1.weight")
                .unwrap()
                .shape(),
            [s.ffn, s.latent]
        );
        for name in [
            "embed_timestep.time_embed.0.weight",
            "embed_timestep.time_embed.2.weight",
            "input_process.poseEmbedding.weight",
            "output_process.poseFinal.weight",
            "embed_cond.0.weight",
            "embed_cond.2.weight",
        ] {
            assert!(m.store.tensors.contains_key(name), "{name}");
        }
    }
    assert_eq!(Preset::paper().hctdiff.layers, 8);
    assert_eq!(Preset::paper().hctdiff.latent, 512);
    assert_eq!(Preset::paper().hctdiff.ffn, 1024);
    assert_eq!(Preset::paper().hctdiff.heads, 4);
}
