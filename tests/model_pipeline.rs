//! The whole model pipeline at the tiny preset through the registry:
//! InterCode → Indexer → InterPred, and HCTFormer; each stage's loss falls,
//! a checkpoint round trip restores a stage, and the predictors give
//! finite outputs of the right shapes for all four conditionings.

mod common;
mod model_toy;
#[path = "../examples/web_assets.rs"]
mod web_assets;

use latentact::checkpoint;
use latentact::model::registry::{
    build_predictor, build_stage, latentact_from_bytes, Checkpoints, LatentActBytes, Method,
    ModelKind,
};
use latentact::model::{Conditioning, Preset, Setting, Stage, Variant};
use latentact::nn::Mode;
use latentact::optim::{AdamW, AdamWConfig};

fn train(stage: &mut dyn Stage, batch: &latentact::data::ClipBatch, steps: usize) -> Vec<f32> {
    let mut opt = AdamW::new(AdamWConfig {
        lr: 1e-3,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(11);
    (0..steps)
        .map(|_| {
            let r = stage.train_step(batch, &mut opt, 1e-3, &mut mode).unwrap();
            assert!(r.total.is_finite(), "{} {r:?}", stage.name());
            r.total
        })
        .collect()
}

#[test]
fn stages_train_and_predictors_predict() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let (n, t) = (16, preset.frames);
    let data = model_toy::dataset("pipeline", n, t);
    let clips: Vec<u32> = (0..n as u32).collect();
    let batch = data.batch(&clips);
    let dir = data.dir.parent().unwrap().join("pipeline-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ckpts = Checkpoints::default();

    // A stage that needs InterCode says which flag is missing.
    let err = build_stage(&ctx, ModelKind::Indexer, &preset, &data, &clips, &ckpts, 1)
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
    let l = train(intercode.as_mut(), &batch, 40);
    eprintln!("intercode {:?}", l);
    // Measured (lavapipe, 40 steps): intercode 0.259 -> 0.099, indexer
    // 3.47 -> 1.94 (ln 32 = 3.47), interpred 0.265 -> 0.100, hctformer
    // 0.253 -> 0.101.
    assert!(l[39] < 0.5 * l[0], "intercode {} -> {}", l[0], l[39]);
    ckpts.intercode = Some(model_toy::save_stage(intercode.as_ref(), &dir));

    let mut indexer =
        build_stage(&ctx, ModelKind::Indexer, &preset, &data, &clips, &ckpts, 2).unwrap();
    // Only the Indexer's own parameters are in its store.
    assert!(indexer
        .params()
        .tensors
        .keys()
        .all(|k| !k.starts_with("quantizer")));
    let l = train(indexer.as_mut(), &batch, 40);
    eprintln!("indexer {:?}", l);
    assert!(l[39] < 0.6 * l[0], "indexer {} -> {}", l[0], l[39]);
    ckpts.indexer = Some(model_toy::save_stage(indexer.as_ref(), &dir));

    let mut interpred = build_stage(
        &ctx,
        ModelKind::InterPred,
        &preset,
        &data,
        &clips,
        &ckpts,
        3,
    )
    .unwrap();
    let l = train(interpred.as_mut(), &batch, 40);
    eprintln!("interpred {:?}", l);
    assert!(l[39] < 0.5 * l[0], "interpred {} -> {}", l[0], l[39]);
    ckpts.interpred = Some(model_toy::save_stage(interpred.as_ref(), &dir));

    let mut hct = build_stage(
        &ctx,
        ModelKind::HctFormer,
        &preset,
        &data,
        &clips,
        &ckpts,
        4,
    )
    .unwrap();
    let l = train(hct.as_mut(), &batch, 40);
    eprintln!("hctformer {:?}", l);
    // Dropout 0.2 in four layers makes single steps noisy (measured: one
    // step at 1.81 between steps at 1.01 and 1.08): compare 4-step means.
    let (first, last) = (
        l[..4].iter().sum::<f32>() / 4.0,
        l[36..].iter().sum::<f32>() / 4.0,
    );
    assert!(last < 0.5 * first, "hctformer {first} -> {last}");
    ckpts.hctformer = Some(model_toy::save_stage(hct.as_ref(), &dir));

    // Checkpoint round trip: a fresh InterPred stage (another seed) loaded
    // from the saved store has the same evaluation loss.
    let want = interpred.eval_loss(&batch).unwrap();
    let mut fresh = build_stage(
        &ctx,
        ModelKind::InterPred,
        &preset,
        &data,
        &clips,
        &ckpts,
        99,
    )
    .unwrap();
    assert_ne!(fresh.eval_loss(&batch).unwrap().total, want.total);
    checkpoint::load(
        ckpts.interpred.as_ref().unwrap(),
        &fresh.params().tensors,
        None,
    )
    .unwrap();
    assert_eq!(fresh.eval_loss(&batch).unwrap(), want);

    for method in [
        Method::LatentAct,
        Method::LatentActExpected,
        Method::InterPredTrueCodes,
        Method::HctFormer,
    ] {
        let mut p = build_predictor(&ctx, method, &preset, &data, &ckpts).unwrap();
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
                    assert_eq!(out.trajectory.len(), n * t * 70, "{method:?} {cond:?}");
                    assert_eq!(out.contact_logits.len(), n * t * 778);
                    assert!(
                        out.trajectory
                            .iter()
                            .chain(&out.contact_logits)
                            .all(|v| v.is_finite()),
                        "{method:?} {cond:?}"
                    );
                }
            }
        }
        // Deterministic prediction is repeatable.
        let cond = Conditioning {
            setting: Setting::Interp,
            variant: Variant::Hand,
            stochastic: false,
        };
        assert_eq!(
            p.predict(&batch, cond).unwrap(),
            p.predict(&batch, cond).unwrap()
        );
    }
    expected_codes_decode_the_mean_latent(&ctx, &preset, &data, &batch, &ckpts);
    web_path_predicts_the_same_without_readbacks(&ctx, &preset, &data, &batch, &ckpts);
    web_assets_example_writes_what_the_pages_load(&ctx, &preset, &data, &ckpts, &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `examples/web_assets.rs` (what web/build.sh runs) on these checkpoints:
/// every kernel case has its inputs and native outputs, every kernel source
/// is there, and the clips and native prediction are LatentAct's on the
/// task split's first test clip.
fn web_assets_example_writes_what_the_pages_load(
    ctx: &std::sync::Arc<latentact::Context>,
    preset: &Preset,
    data: &latentact::data::Dataset,
    ckpts: &Checkpoints,
    dir: &std::path::Path,
) {
    let run = dir.join("web-run");
    for (stage, path) in [
        ("intercode", &ckpts.intercode),
        ("indexer", &ckpts.indexer),
        ("interpred", &ckpts.interpred),
    ] {
        std::fs::create_dir_all(run.join(stage)).unwrap();
        std::fs::copy(
            path.as_ref().unwrap(),
            run.join(stage).join("best.safetensors"),
        )
        .unwrap();
    }
    let out = dir.join("web-assets");
    let arg = |p: &std::path::Path| p.display().to_string();
    web_assets::run(&[
        arg(&data.dir),
        arg(&run),
        arg(&out),
        "1".into(),
        "tiny".into(),
    ])
    .unwrap_or_else(|e| panic!("examples/web_assets.rs: {e:#}"));

    let cases: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("kernels.json")).unwrap()).unwrap();
    assert!(cases.len() >= 15, "{} kernel cases", cases.len());
    for c in &cases {
        let name = c["name"].as_str().unwrap();
        for side in ["in", "out"] {
            let f = out
                .join("kernels")
                .join(format!("{name}.{side}.safetensors"));
            assert!(f.exists(), "{}", f.display());
        }
    }
    let sources: Vec<String> =
        serde_json::from_slice(&std::fs::read(out.join("wgsl.json")).unwrap()).unwrap();
    assert!(sources.iter().any(|s| s == "lbs.wgsl") && sources.len() > 30);
    for s in &sources {
        let text = std::fs::read_to_string(out.join("wgsl").join(s)).unwrap();
        assert!(
            !text.contains("//! include"),
            "{s}: includes left unexpanded"
        );
    }

    let clip = web_assets::test_clips(data).unwrap()[0];
    let batch = data.batch(&[clip]);
    let clips = std::fs::read(out.join("clips.safetensors")).unwrap();
    assert_eq!(
        latentact::data::ClipBatch::from_safetensors(&clips, "clips").unwrap(),
        batch
    );
    let native = latentact::tensor_io::read_safetensors(&out.join("native.safetensors")).unwrap();
    let mut p = build_predictor(ctx, Method::LatentAct, preset, data, ckpts).unwrap();
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    let want = p.predict(&batch, cond).unwrap();
    match &native["trajectory"] {
        latentact::tensor_io::HostTensor::F32 { shape, data } => {
            assert_eq!(shape, &[1, preset.frames, 70]);
            assert_eq!(data, &want.trajectory);
        }
        other => panic!("trajectory is {other:?}"),
    }
    assert_eq!(native["vertices"].shape(), [1, preset.frames, 778, 3]);
}

/// `CodeDecoding::Expected` decodes Σ_q Σ_k softmax(logits)_k · codebook_q[k],
/// checked on the host from the Indexer's logits and the codebooks; and it
/// is not what argmax decodes (an untrained Indexer is far from one-hot).
fn expected_codes_decode_the_mean_latent(
    ctx: &std::sync::Arc<latentact::Context>,
    preset: &Preset,
    data: &latentact::data::Dataset,
    batch: &latentact::data::ClipBatch,
    ckpts: &Checkpoints,
) {
    use latentact::autograd::Tape;
    use latentact::model::inputs::Choices;
    let read = |p: &Option<std::path::PathBuf>| std::fs::read(p.as_ref().unwrap()).unwrap();
    let (ic, ix, ip) = (
        read(&ckpts.intercode),
        read(&ckpts.indexer),
        read(&ckpts.interpred),
    );
    let name = std::path::Path::new("in memory");
    let m = latentact_from_bytes(
        ctx,
        preset,
        data.dims(),
        LatentActBytes {
            intercode: (&ic, name),
            indexer: (&ix, name),
            interpred: (&ip, name),
        },
    )
    .unwrap();
    let cond = Conditioning {
        setting: Setting::Interp,
        variant: Variant::NoHand,
        stochastic: false,
    };
    let choices = Choices::fixed(batch.len(), cond);
    let got = m
        .indexer
        .expected_latents(batch, &choices, &m.intercode.rvq, &m.intercode.store)
        .unwrap();
    let (b, t, q, k, d) = (
        batch.len(),
        preset.frames,
        preset.quantizers,
        preset.codebook_size,
        preset.d_model,
    );
    assert_eq!(got.shape(), [b, t, d]);
    let tape = Tape::new();
    let p = m.indexer.store.bind(&tape);
    let logits = m
        .indexer
        .logits(&p, &tape, batch, &choices, &mut Mode::eval())
        .unwrap()
        .value
        .to_vec()
        .unwrap();
    let books: Vec<Vec<f32>> = (0..q)
        .map(|i| {
            m.intercode
                .rvq
                .codebook(&m.intercode.store, i)
                .unwrap()
                .to_vec()
                .unwrap()
        })
        .collect();
    let mut want = vec![0f64; b * t * d];
    for bi in 0..b {
        for qi in 0..q {
            for ti in 0..t {
                let row = &logits[((bi * q + qi) * t + ti) * k..][..k];
                let top = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
                let e: Vec<f64> = row.iter().map(|&l| (l as f64 - top).exp()).collect();
                let z: f64 = e.iter().sum();
                for (ki, ek) in e.iter().enumerate() {
                    for di in 0..d {
                        want[(bi * t + ti) * d + di] += ek / z * books[qi][ki * d + di] as f64;
                    }
                }
            }
        }
    }
    let got = got.to_vec().unwrap();
    let worst = got
        .iter()
        .zip(&want)
        .map(|(&g, &w)| (g as f64 - w).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-4,
        "expected latents differ from the host's by {worst}"
    );
    let codes = m.indexer.predict_codes(batch, &choices, None).unwrap();
    let argmax = m
        .intercode
        .rvq
        .decode(&m.intercode.store, &codes)
        .unwrap()
        .to_vec()
        .unwrap();
    let apart = argmax
        .iter()
        .zip(&got)
        .map(|(a, g)| (a - g).abs())
        .fold(0.0, f32::max);
    assert!(
        apart > 1e-3,
        "the expected latent equals argmax's ({apart})"
    );
}

/// The browser's way (web/src/lib.rs): LatentAct from checkpoint bytes,
/// recorded without a single readback (a page cannot wait for one), then
/// read back by awaiting; the same prediction as `build_predictor`'s.
fn web_path_predicts_the_same_without_readbacks(
    ctx: &std::sync::Arc<latentact::Context>,
    preset: &Preset,
    data: &latentact::data::Dataset,
    batch: &latentact::data::ClipBatch,
    ckpts: &Checkpoints,
) {
    let read = |p: &Option<std::path::PathBuf>| std::fs::read(p.as_ref().unwrap()).unwrap();
    let (ic, ix, ip) = (
        read(&ckpts.intercode),
        read(&ckpts.indexer),
        read(&ckpts.interpred),
    );
    let name = std::path::Path::new("in memory");
    let before = ctx.readbacks();
    let mut web = latentact_from_bytes(
        ctx,
        preset,
        data.dims(),
        LatentActBytes {
            intercode: (&ic, name),
            indexer: (&ix, name),
            interpred: (&ip, name),
        },
    )
    .unwrap();
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    let on_device = web.predict_on_device(batch, cond).unwrap();
    assert_eq!(
        ctx.readbacks(),
        before,
        "loading and predicting read back from the device before the result was asked for"
    );
    let got = pollster::block_on(on_device.read_async()).unwrap();
    assert_eq!(
        ctx.readbacks(),
        before + 2,
        "the trajectory and the contact logits"
    );
    let mut native = build_predictor(ctx, Method::LatentAct, preset, data, ckpts).unwrap();
    assert_eq!(got, native.predict(batch, cond).unwrap());
}
