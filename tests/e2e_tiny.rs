//! The whole LatentAct pipeline end to end at the tiny preset on a small
//! synthetic world: `run_demo` synthesises clips, trains InterCode, the
//! Indexer, InterPred and HCTFormer, evaluates both methods in all four
//! settings and writes the report. Every stage's loss must fall and the
//! InterCode codebook must stay in use (no collapse onto a few codes).

mod common;

use latentact::model::registry::ModelKind;
use latentact::model::Preset;
use latentact::pipeline::demo::{run_demo, DemoPlan};
use latentact::pipeline::StagePlan;
use latentact::train::history::LossHistory;

/// Floor on the fraction of the K = 32 codes an InterCode training batch
/// (8 clips × 8 frames = 64 tokens) picks, averaged over the last steps, per
/// quantizer. Measured on lavapipe: 0.47 and 0.84; losses InterCode 0.45 -> 0.25,
/// Indexer 3.46 -> 2.94, InterPred 0.43 -> 0.25, HCTFormer 0.45 -> 0.24.
const CODEBOOK_USAGE_FLOOR: f32 = 0.15;

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len() as f32
}

/// The tiny preset, sampling the diffusion methods with 5 DDIM steps to
/// keep the test short.
fn tiny() -> Preset {
    Preset {
        sampling_steps: 5,
        ..Preset::tiny()
    }
}

#[test]
fn tiny_pipeline_trains_every_stage_and_reports() {
    let ctx = common::ctx();
    let out = std::env::temp_dir().join(format!("latentact-e2e-tiny-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let stage = |epochs| StagePlan {
        epochs,
        max_steps: None,
        time_budget: None,
        patience: None,
    };
    let plan = DemoPlan {
        clips: 48,
        frames: 8,
        preset: tiny(),
        stages: vec![
            (ModelKind::InterCode, stage(8)),
            (ModelKind::Indexer, stage(24)),
            (ModelKind::InterPred, stage(8)),
            // Four post-norm layers with dropout 0.2 (the official
            // FeedForward) start slower than one: 40 steps gave a factor of
            // 0.96 (measured), so it gets twice the epochs.
            (ModelKind::HctFormer, stage(16)),
            (ModelKind::HctDiff, stage(8)),
            (ModelKind::LatentActDiff, stage(8)),
        ],
        renders: 1,
        figure_size: 64,
        world: latentact::synth::World::V1,
        ablation: None,
    };
    let report = run_demo(&ctx, &plan, None, &out, 3, None).unwrap();
    assert!(report.is_file());

    for kind in plan.stages.iter().map(|s| s.0) {
        let dir = out.join(kind.name());
        let h = LossHistory::read(&dir.join(LossHistory::FILE)).unwrap();
        let totals: Vec<f32> = h.train.iter().map(|r| r.total).collect();
        assert!(
            totals.len() >= 16,
            "{}: {} steps",
            kind.name(),
            totals.len()
        );
        let (first, last) = (mean(&totals[..4]), mean(&totals[totals.len() - 4..]));
        eprintln!("{}: train loss {first:.4} -> {last:.4}", kind.name());
        // The Indexer's cross-entropy starts at ln K = 3.47 and falls slowest;
        // the trajectory losses include the keypoint term (weight 10), whose
        // share falls more slowly in 40 steps at lr 3e-4 (measured: InterCode
        // 1.47 -> 1.30, a factor of 0.89).
        let factor = if kind == ModelKind::Indexer {
            0.95
        } else {
            0.92
        };
        assert!(
            last < factor * first,
            "{}: loss did not fall ({first} -> {last})",
            kind.name()
        );
        assert!(dir.join("best.safetensors").is_file() && dir.join("loss.png").is_file());
        if kind == ModelKind::InterCode {
            let tail = &h.train[h.train.len() - 4..];
            let q = tail[0].codebook.len();
            assert_eq!(q, Preset::tiny().quantizers);
            for layer in 0..q {
                // Layers skipped by quantize dropout report 0; take the max.
                let usage = tail
                    .iter()
                    .map(|r| r.codebook[layer].0)
                    .fold(0.0f32, f32::max);
                eprintln!("intercode quantizer {layer}: usage {usage:.3}");
                assert!(
                    usage >= CODEBOOK_USAGE_FLOOR,
                    "quantizer {layer}: usage {usage} < {CODEBOOK_USAGE_FLOOR}"
                );
            }
        }
    }

    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let results = metrics["results"].as_array().unwrap();
    assert_eq!(
        results.len(),
        32,
        "(LatentAct argmax and expected + HCTFormer + HCTDiff + LatentAct-Diff + 2 lookup \
         floors + NN retrieval) × 2 settings × 2 variants"
    );
    for r in results {
        for key in ["mpjpe_cm", "pa_mpjpe_cm", "f1"] {
            let v = r[key].as_f64().unwrap();
            assert!(v.is_finite() && v >= 0.0, "{key} = {v} in {r}");
        }
        assert!(r["pa_mpjpe_cm"].as_f64() <= r["mpjpe_cm"].as_f64(), "{r}");
    }
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(
        md.contains("| LatentAct |")
            && md.contains("| LatentAct (expected codes) |")
            && md.contains("| HCTFormer |")
            && md.contains("| HCTDiff |")
            && md.contains("| LatentAct-Diff |")
            && md.contains("DDIM with 5 steps")
            && md.contains("| Action mean |")
            && md.contains("| NN retrieval |"),
        "{md}"
    );
    benchmark_evaluates_val_and_test_with_the_oracles(&ctx, &out.join("data"), &out.join("bench"));
    let _ = std::fs::remove_dir_all(&out);
}

/// `run_benchmark` on the demo's world, one epoch per stage: a val grid
/// (where choices are made) and a test grid, each with both oracles, the
/// Indexer's per-quantizer table, and a rerun that skips what exists.
fn benchmark_evaluates_val_and_test_with_the_oracles(
    ctx: &std::sync::Arc<latentact::Context>,
    data: &std::path::Path,
    out: &std::path::Path,
) {
    use latentact::data::SplitKind;
    use latentact::eval::MetricsFile;
    use latentact::pipeline::benchmark::{benchmark_methods, run_benchmark};
    let plan = StagePlan {
        epochs: 1,
        max_steps: None,
        time_budget: None,
        patience: None,
    };
    // The benchmark's defaults of InterCode's dead-code reset and the
    // contact module's unknown (the CLI's).
    let tiny = Preset {
        dead_code_reset: latentact::ops::vq_ema::DeadCodeReset::FirstRows,
        contact_unknown: latentact::model::contact_module::ContactUnknown::Volume,
        contact_volume: latentact::model::contact_module::ContactVolume::Vertices,
        intercode_images: latentact::model::inputs::InterCodeImages::PerFrame,
        goal_input: latentact::model::inputs::GoalInput::Sum,
        ..tiny()
    };
    use latentact::pipeline::benchmark::SettingModels;
    let bench_with = |ablation, models, diffusion, out: &std::path::Path| {
        run_benchmark(
            ctx,
            data,
            &[SplitKind::Task],
            &tiny,
            &plan,
            5,
            None,
            ablation,
            models,
            diffusion,
            out,
        )
        .unwrap()
    };
    let bench_into =
        |ablation, models, out: &std::path::Path| bench_with(ablation, models, true, out);
    let bench = |ablation| bench_into(ablation, SettingModels::Shared, out);
    let report = bench(None);
    let rows = benchmark_methods().len() * 4;
    for (part, dir) in [
        ("val", out.join("task").join("val")),
        ("test", out.join("task")),
    ] {
        let m = MetricsFile::read(&dir.join(MetricsFile::FILE)).unwrap();
        assert_eq!(m.part, part);
        assert_eq!(m.results.len(), rows, "{part}");
    }
    assert!(out.join("task/val/indexer.md").is_file());

    // A stage folder without finished.json (one from before the marker, or
    // a run cut off) counts as finished only where its history shows a
    // rule of the plan ended it; else the rerun resumes it.
    {
        use latentact::pipeline::benchmark::finished_stage;
        let cut = out.parent().unwrap().join("cut-hctformer");
        std::fs::create_dir_all(&cut).unwrap();
        for f in std::fs::read_dir(out.join("task/hctformer")).unwrap() {
            let f = f.unwrap().path();
            if f.is_file() && f.file_name().unwrap() != "finished.json" {
                std::fs::copy(&f, cut.join(f.file_name().unwrap())).unwrap();
            }
        }
        let line = finished_stage(&cut, &plan).unwrap().unwrap();
        assert_eq!(line.stop, "epochs (from its history)");
        let longer = StagePlan {
            epochs: 3,
            ..plan.clone()
        };
        assert!(finished_stage(&cut, &longer).unwrap().is_none());
        let marked = finished_stage(&out.join("task/hctformer"), &longer).unwrap();
        assert_eq!(marked.unwrap().stop, "epochs");
    }

    // --no-diffusion: the regressors' stages and rows only; a later run
    // without it trains the diffusion stages and adds their rows to the
    // same metrics, leaving the others as they were.
    let staged = out.parent().unwrap().join("bench-staged");
    for kind in ["intercode", "indexer", "interpred", "hctformer"] {
        let (from, to) = (out.join("task").join(kind), staged.join("task").join(kind));
        std::fs::create_dir_all(&to).unwrap();
        for f in [latentact::train::BEST, latentact::train::LAST] {
            std::fs::copy(from.join(f), to.join(f)).unwrap();
        }
    }
    bench_with(None, SettingModels::Shared, false, &staged);
    let val = |dir: &std::path::Path| {
        MetricsFile::read(&dir.join("task/val").join(MetricsFile::FILE)).unwrap()
    };
    let before = val(&staged);
    assert_eq!(before.results.len(), rows - 2 * 4);
    assert!(before.results.iter().all(|r| !r.method.contains("Diff")));
    assert!(!staged.join("task/hctdiff").exists());
    // A diffusion checkpoint left by a stage cut off half-way gets no row
    // under --no-diffusion.
    let leftover = staged.join("task/hctdiff");
    std::fs::create_dir_all(&leftover).unwrap();
    std::fs::copy(
        out.join("task/hctdiff").join(latentact::train::BEST),
        leftover.join(latentact::train::BEST),
    )
    .unwrap();
    bench_with(None, SettingModels::Shared, false, &staged);
    assert_eq!(val(&staged), before);
    std::fs::remove_dir_all(&leftover).unwrap();
    bench_with(None, SettingModels::Shared, true, &staged);
    let after = val(&staged);
    assert_eq!(after.results.len(), rows);
    assert!(staged
        .join("task/latentact-diff")
        .join(latentact::train::BEST)
        .is_file());
    for r in &before.results {
        assert!(
            after.results.iter().any(|a| a == r),
            "{} {} {} changed",
            r.method,
            r.setting,
            r.variant
        );
    }
    let names: Vec<&str> = after.results.iter().map(|r| r.method.as_str()).collect();
    let diff = names.iter().position(|n| *n == "HCTDiff").unwrap();
    assert!(
        diff < names.iter().position(|n| *n == "Action mean").unwrap(),
        "the merged rows keep the report's order: {names:?}"
    );
    let md = std::fs::read_to_string(&report).unwrap();
    for want in [
        "## Results: task split, val part",
        "## Results: task split, test part",
        "| InterPred on true codes (oracle) |",
        "| InterCode recon (oracle) |",
        "| LatentAct (expected codes) |",
        "## The Indexer per quantizer: task split",
    ] {
        assert!(md.contains(want), "no {want:?} in\n{md}");
    }
    for want in [
        "## Paired differences: task split, val part",
        "## Paired differences: task split, test part",
        "| LatentAct − HCTFormer | forecast hand |",
        "| LatentAct-Diff − HCTDiff | interp nohand |",
    ] {
        assert!(md.contains(want), "no {want:?} in\n{md}");
    }
    // Every row keeps its clips' figures, and a file from before they were
    // kept (rows without them) is evaluated again, to the same figures.
    let val_file = out.join("task/val").join(MetricsFile::FILE);
    let full = MetricsFile::read(&val_file).unwrap();
    assert!(full.results.iter().all(|r| r.per_clip.len() == r.clips));
    let mut old = full.clone();
    old.results.iter_mut().for_each(|r| r.per_clip.clear());
    old.write(&val_file).unwrap();
    let again = bench(None);
    let md2 = std::fs::read_to_string(&again).unwrap();
    assert!(md2.contains("epochs; skipped"), "{md2}");
    assert_eq!(MetricsFile::read(&val_file).unwrap(), full);
    assert!(
        md2.contains("| InterPred on true codes (oracle) |"),
        "{md2}"
    );

    // Table 5: the grid again without the contact-map loss, into its own
    // folder (it must not resume from the full models' checkpoints).
    use latentact::pipeline::benchmark::Ablation;
    let ablated = bench(Some(Ablation::NoContact));
    assert_eq!(ablated, out.join("no-contact").join("report.md"));
    let md3 = std::fs::read_to_string(&ablated).unwrap();
    assert!(
        md3.contains("ablation no-contact") && !md3.contains("skipped"),
        "{md3}"
    );
    let weights = |run: &std::path::Path, kind| {
        let best = latentact::pipeline::stage_dir(run, kind).join(latentact::train::BEST);
        let (_, info) = latentact::checkpoint::read(&best).unwrap();
        info.extra["loss_weights"].clone()
    };
    use latentact::model::registry::ModelKind;
    for kind in [
        ModelKind::InterCode,
        ModelKind::InterPred,
        ModelKind::HctFormer,
        ModelKind::HctDiff,
        ModelKind::LatentActDiff,
    ] {
        let full = weights(&out.join("task"), kind);
        let none = weights(&out.join("no-contact/task"), kind);
        assert!(
            !full.contains("contact: 0.0") && none.contains("contact: 0.0"),
            "{kind:?}: {full} vs {none}"
        );
    }
    let intercode = latentact::pipeline::stage_dir(&out.join("task"), ModelKind::InterCode)
        .join(latentact::train::BEST);
    let (_, info) = latentact::checkpoint::read(&intercode).unwrap();
    assert_eq!(info.extra["dead_code_reset"], "official");
    assert_eq!(info.extra["intercode_images"], "per-frame");
    let indexer = latentact::pipeline::stage_dir(&out.join("task"), ModelKind::Indexer)
        .join(latentact::train::BEST);
    let (_, info) = latentact::checkpoint::read(&indexer).unwrap();
    assert_eq!(info.extra["goal_input"], "sum");
    assert!(md.contains("summed into one input (official)"), "{md}");
    assert!(md.contains("each frame's own features (official)"), "{md}");
    assert!(md.contains("the first K (official)"), "{md}");
    let m = MetricsFile::read(&out.join("no-contact/task/val").join(MetricsFile::FILE)).unwrap();
    assert_eq!(m.results.len(), rows);
    assert!(md.contains("learned 16³ volume"), "{md}");
    assert!(md.contains("every contact vertex (official)"), "{md}");

    // The official layout: one InterCode, every later stage once per
    // setting, each setting scored by its own models; the report merges
    // the four groups into one grid.
    let per = out.join("per-setting");
    let report = bench_into(None, SettingModels::PerSetting, &per);
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.contains("One model per setting"), "{md}");
    let task = per.join("task");
    assert!(latentact::pipeline::stage_dir(&task, ModelKind::InterCode)
        .join(latentact::train::BEST)
        .is_file());
    for setting in [
        "forecast-hand",
        "forecast-nohand",
        "interp-hand",
        "interp-nohand",
    ] {
        for kind in [
            ModelKind::Indexer,
            ModelKind::InterPred,
            ModelKind::HctFormer,
        ] {
            let best = latentact::pipeline::stage_dir(&task.join(setting), kind)
                .join(latentact::train::BEST);
            let (_, info) = latentact::checkpoint::read(&best).unwrap();
            assert_eq!(info.extra["trained_for"], setting, "{kind:?}");
        }
        let m = MetricsFile::read(&task.join(setting).join("val").join(MetricsFile::FILE)).unwrap();
        assert_eq!(m.results.len(), benchmark_methods().len(), "{setting}");
        assert!(m
            .results
            .iter()
            .all(|r| format!("{}-{}", r.setting, r.variant) == setting));
    }
    assert!(md.contains("(task, interp-nohand)"), "{md}");
    assert!(md.contains("| InterPred on true codes (oracle) |"), "{md}");
    assert!(task.join("forecast-hand/val/indexer.md").is_file());
}
