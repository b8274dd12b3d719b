//! LatentAct-Diff at the tiny preset through the registry: it needs an
//! InterCode, its loss falls on a toy batch, its checkpoint holds only its
//! own parameters and round trips, the predictor gives finite outputs of
//! the right shapes in all four conditionings, sampling is reproducible by
//! seed and guidance scale 0 is the unconditional model. Also its
//! structure: HCTDiff's network at width D, counted at every preset.

mod common;
mod model_toy;

use latentact::checkpoint;
use latentact::data::{ClipBatch, FeatureDims};
use latentact::model::contact_module::{GridRange, FEATURES};
use latentact::model::intercode::InterCode;
use latentact::model::latentact_diff::{condition_width, LatentActDiff};
use latentact::model::registry::{
    build_predictor, build_stage, load_intercode, Checkpoints, Method, ModelKind,
};
use latentact::model::{Conditioning, Preset, Setting, Stage, Variant};
use latentact::nn::{DeviceRng, Mode};
use latentact::optim::{AdamW, AdamWConfig};

const STEPS: usize = 40;

fn train(stage: &mut dyn Stage, batch: &ClipBatch, steps: usize) -> Vec<f32> {
    let mut opt = AdamW::new(AdamWConfig {
        lr: 1e-3,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(11);
    (0..steps)
        .map(|_| {
            let r = stage.train_step(batch, &mut opt, 1e-3, &mut mode).unwrap();
            assert!(r.total.is_finite(), "{r:?}");
            r.total
        })
        .collect()
}

#[test]
fn latentact_diff_trains_round_trips_and_samples() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let (n, t) = (16, preset.frames);
    let data = model_toy::dataset("latentact-diff", n, t);
    let clips: Vec<u32> = (0..n as u32).collect();
    let batch = data.batch(&clips);
    let dir = data.dir.parent().unwrap().join("latentact-diff-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ckpts = Checkpoints::default();

    let err = build_stage(
        &ctx,
        ModelKind::LatentActDiff,
        &preset,
        &data,
        &clips,
        &ckpts,
        4,
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("--intercode"), "{err}");
    let mut intercode = build_stage(
        &ctx,
        ModelKind::InterCode,
        &preset,
        &data,
        &clips,
        &ckpts,
        1,
    )
    .unwrap();
    train(intercode.as_mut(), &batch, 20);
    ckpts.intercode = Some(model_toy::save_stage(intercode.as_ref(), &dir));

    let mut stage = build_stage(
        &ctx,
        ModelKind::LatentActDiff,
        &preset,
        &data,
        &clips,
        &ckpts,
        4,
    )
    .unwrap();
    assert_eq!(stage.name(), "latentact-diff");
    // Only the denoiser's own parameters: InterCode stays in its own store.
    assert!(stage
        .params()
        .tensors
        .keys()
        .all(|k| !k.starts_with("rvq") && !k.starts_with("decoder.")));
    // Every step draws new timesteps and noise, so the training losses are
    // noisy: compare the validation loss (fixed timesteps and noise).
    let before = stage.eval_loss(&batch).unwrap();
    let t0 = std::time::Instant::now();
    let l = train(stage.as_mut(), &batch, STEPS);
    eprintln!(
        "latentact-diff {l:?} ({:?} for {STEPS} steps)",
        t0.elapsed()
    );
    let after = stage.eval_loss(&batch).unwrap();
    eprintln!("validation {before:?}\n  -> {after:?}");
    let x0 = |r: &latentact::model::StepReport| r.terms.iter().find(|(n, _)| n == "x0").unwrap().1;
    assert!(
        after.total < 0.7 * before.total,
        "{} -> {}",
        before.total,
        after.total
    );
    assert!(
        x0(&after) < 0.7 * x0(&before),
        "x0 {} -> {}",
        x0(&before),
        x0(&after)
    );
    ckpts.latentact_diff = Some(model_toy::save_stage(stage.as_ref(), &dir));

    // A repeatable validation loss, restored by a checkpoint round trip.
    let want = stage.eval_loss(&batch).unwrap();
    assert_eq!(stage.eval_loss(&batch).unwrap(), want);
    let mut fresh = build_stage(
        &ctx,
        ModelKind::LatentActDiff,
        &preset,
        &data,
        &clips,
        &ckpts,
        99,
    )
    .unwrap();
    assert_ne!(fresh.eval_loss(&batch).unwrap().total, want.total);
    checkpoint::load(
        ckpts.latentact_diff.as_ref().unwrap(),
        &fresh.params().tensors,
        None,
    )
    .unwrap();
    assert_eq!(fresh.eval_loss(&batch).unwrap(), want);

    // The predictor needs both checkpoints.
    let only = Checkpoints {
        latentact_diff: ckpts.latentact_diff.clone(),
        ..Checkpoints::default()
    };
    let err = build_predictor(&ctx, Method::LatentActDiff, &preset, &data, &only)
        .err()
        .unwrap();
    assert!(err.to_string().contains("--intercode"), "{err}");
    let mut p = build_predictor(&ctx, Method::LatentActDiff, &preset, &data, &ckpts).unwrap();
    let det = Conditioning {
        setting: Setting::Interp,
        variant: Variant::Hand,
        stochastic: false,
    };
    let first_det = p.predict(&batch, det).unwrap();
    let mut forecast = None;
    for setting in [Setting::Forecast, Setting::Interp] {
        for variant in [Variant::Hand, Variant::NoHand] {
            for stochastic in [false, true] {
                let cond = Conditioning {
                    setting,
                    variant,
                    stochastic,
                };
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
                if setting == Setting::Forecast && variant == Variant::Hand && !stochastic {
                    forecast = Some(out);
                }
            }
        }
    }
    assert_eq!(p.predict(&batch, det).unwrap(), first_det);
    assert_ne!(forecast.unwrap().trajectory, first_det.trajectory);

    let ic = load_intercode(
        &ctx,
        &preset,
        data.dims(),
        ckpts.intercode.as_ref().unwrap(),
    )
    .unwrap();
    let range = GridRange::from_points(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &[true, true]).unwrap();
    let m = LatentActDiff::new(&ctx, &preset, data.dims(), range, ic, 0).unwrap();
    checkpoint::load(
        ckpts.latentact_diff.as_ref().unwrap(),
        &m.store.tensors,
        None,
    )
    .unwrap();
    sampling_is_seeded_and_guidance_zero_is_unconditional(m, &batch);
    let _ = std::fs::remove_dir_all(&dir);
}

fn sampling_is_seeded_and_guidance_zero_is_unconditional(mut m: LatentActDiff, batch: &ClipBatch) {
    // Fewer steps keep the test short; nothing below depends on 50.
    m.sampler.method = latentact::diffusion::Method::Ddim {
        steps: 10,
        eta: 0.0,
    };
    // The unconditional model decodes with the hand-visible image, so the
    // comparison with s = 0 uses that variant.
    let cond = Some(Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    });
    let draw = |m: &LatentActDiff, cond: Option<Conditioning>, seed: u32| {
        let mut rng = DeviceRng::new(seed);
        let out = m.sample(batch, cond, &mut rng).unwrap();
        assert!(rng.state.offset > 0, "sampling drew nothing");
        out
    };
    let a = draw(&m, cond, 3);
    assert_eq!(draw(&m, cond, 3), a, "the same seed, another sample");
    assert_ne!(
        draw(&m, cond, 4).trajectory,
        a.trajectory,
        "another seed, the same sample"
    );
    let uncond = draw(&m, None, 3);
    assert_ne!(uncond.trajectory, a.trajectory);
    m.sampler.guidance = 0.0;
    assert_eq!(
        draw(&m, cond, 3),
        uncond,
        "s = 0 must be the unconditional model"
    );
    m.sampler.guidance = 1.0;
    let conditional = draw(&m, cond, 3);
    assert_ne!(conditional.trajectory, uncond.trajectory);
    assert_ne!(conditional.trajectory, a.trajectory);
}

/// HCTDiff's MDM modules at input and output width D and the condition
/// width of InterPred's clip inputs, the contact module and `goal_unknown`.
fn expected_count(preset: &Preset, dims: &FeatureDims, contact_module: usize) -> usize {
    let s = preset.hctdiff;
    let (l, f, d) = (s.latent, s.ffn, preset.d_model);
    let layer = (3 * l * l + 3 * l) + (l * l + l) + (l * f + f) + (f * l + l) + 4 * l;
    let timestep = 2 * (l * l + l);
    let cond = (condition_width(dims) * l + l) + (l * l + l);
    let io = (d * l + l) + (l * d + d);
    s.layers * layer + timestep + cond + io + contact_module + dims.image
}

#[test]
fn latentact_diff_is_mdm_over_the_latent_at_every_preset() {
    let ctx = common::ctx();
    let dims = FeatureDims::default();
    let range = GridRange::from_points(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], &[true, true]).unwrap();
    assert_eq!(
        condition_width(&dims),
        2 * dims.image + dims.text + FEATURES
    );
    for preset in [Preset::tiny(), Preset::small(), Preset::paper()] {
        let ic = InterCode::new(&ctx, &preset, dims, range, 0).unwrap();
        let m = LatentActDiff::new(&ctx, &preset, dims, range, ic, 0).unwrap();
        let count = |pred: &dyn Fn(&str) -> bool| -> usize {
            m.store
                .tensors
                .iter()
                .filter(|(k, _)| !m.store.frozen.contains(*k) && pred(k))
                .map(|(_, v)| v.numel())
                .sum()
        };
        let contact = count(&|k| k.starts_with("contact_module."));
        let all = count(&|_| true);
        let s = preset.hctdiff;
        eprintln!(
            "{}: D = {}, {} layers, {} heads, latent {}, FFN {}: {all} learned parameters \
             ({contact} in the contact module)",
            preset.name, preset.d_model, s.layers, s.heads, s.latent, s.ffn
        );
        assert_eq!(
            all,
            expected_count(&preset, &dims, contact),
            "{}",
            preset.name
        );
        assert_eq!(
            m.store
                .get("input_process.poseEmbedding.weight")
                .unwrap()
                .shape(),
            [s.latent, preset.d_model]
        );
    }
}
