//! `eval --samples N` through the binary on tiny checkpoints: N = 1 writes
//! the deterministic metrics.json byte for byte; N = 4 gives LatentAct
//! (Gumbel-sampled codes) and HCTDiff (new DDIM noise) best-of-N ≤ mean
//! and diversity > 0, a deterministic method diversity 0 and best = mean =
//! its MPJPE; best-of-N and diversity recomputed here on the host from
//! per-sample predictions match the reported ones; the same command gives
//! the same numbers; bad N is a clear error.

use std::path::Path;

use latentact::data::Dataset;
use latentact::eval::{pairwise_distance_cm, HandSkinner, MetricsFile, SettingResult};
use latentact::metrics::pose::pose_errors_host;
use latentact::model::registry::{build_predictor, Method};
use latentact::model::{Conditioning, Preset, Setting, Variant};
use latentact::pipeline::{checkpoints_in, eval_clips, parse_split};
use latentact::runtime::Context;

const N: usize = 4;

mod cli_common;
use cli_common::{fresh_root, p, run, succeeds, synth_small, text};

fn train(ds: &Path, run_dir: &Path, model: &str, extra: &[&str]) {
    let out = run_dir.join(model);
    let mut args = vec![
        "train",
        model,
        "--data",
        p(ds),
        "--preset",
        "tiny",
        "--steps",
        "3",
        "--out",
        p(&out),
    ];
    args.extend_from_slice(extra);
    succeeds(run(&args));
}

fn row<'a>(m: &'a MetricsFile, method: &str) -> &'a SettingResult {
    m.results
        .iter()
        .find(|r| r.method == method)
        .unwrap_or_else(|| panic!("no {method} row in {m:#?}"))
}

/// Best-of-N MPJPE and diversity of `method` recomputed on the host: a
/// fresh predictor, per batch the deterministic pass first (as eval makes
/// it) and then N stochastic predictions, as eval draws them.
fn host_figures(ds: &Path, run_dir: &Path, method: Method) -> (f64, f64) {
    let ctx = Context::new().unwrap();
    let data = Dataset::open(ds).unwrap();
    let mut preset = Preset::by_name("tiny").unwrap();
    preset.frames = data.frames();
    let skinner =
        HandSkinner::new(&ctx, &latentact::mano::load_or_procedural(None).unwrap()).unwrap();
    let mut pred = build_predictor(&ctx, method, &preset, &data, &checkpoints_in(run_dir)).unwrap();
    let clips = eval_clips(&data, parse_split("task").unwrap(), "test").unwrap();
    let cond = |stochastic| Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic,
    };
    // The deterministic pass over every batch comes before the samples.
    for batch in data.batches(&clips, preset.batch_size, None, false) {
        pred.predict(&batch, cond(false)).unwrap();
    }
    let (mut best, mut diversity, mut seen) = (0.0, 0.0, 0);
    for batch in data.batches(&clips, preset.batch_size, None, false) {
        let (b, t) = (batch.len(), batch.frames);
        let gt = skinner.skin(&batch.trajectory, "gt").unwrap().keypoints;
        let samples: Vec<Vec<f32>> = (0..N)
            .map(|_| {
                let p = pred.predict(&batch, cond(true)).unwrap();
                skinner.skin(&p.trajectory, "pred").unwrap().keypoints
            })
            .collect();
        let errors: Vec<Vec<f64>> = samples
            .iter()
            .map(|k| pose_errors_host(k, &gt, &[b, t, 21, 3]).unwrap().mpjpe_cm)
            .collect();
        for c in 0..b {
            best += errors.iter().map(|e| e[c]).fold(f64::INFINITY, f64::min);
            diversity += pairwise_distance_cm(&samples, c, t * 21);
        }
        seen += b;
    }
    (best / seen as f64, diversity / seen as f64)
}

#[test]
fn eval_samples_best_of_n_mean_and_diversity() {
    let root = fresh_root("eval-samples");
    let ds = synth_small(&root);
    let run_dir = root.join("run");
    train(&ds, &run_dir, "intercode", &[]);
    let ic = run_dir.join("intercode/best.safetensors");
    train(&ds, &run_dir, "indexer", &["--intercode", p(&ic)]);
    train(&ds, &run_dir, "interpred", &["--intercode", p(&ic)]);
    train(&ds, &run_dir, "hctdiff", &[]);

    let eval = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--data",
            p(&ds),
            "--preset",
            "tiny",
            "--methods",
            "latentact,hctdiff,action-mean",
            "--settings",
            "forecast",
            "--variants",
            "hand",
            "--checkpoints",
            p(&run_dir),
            "--out",
            p(out),
        ];
        args.extend_from_slice(extra);
        let printed = succeeds(run(&args));
        (
            printed,
            MetricsFile::read(&out.join("metrics.json")).unwrap(),
        )
    };

    // --samples 1 is today's eval, file for file.
    let (plain_dir, one_dir) = (root.join("plain"), root.join("one"));
    eval(&plain_dir, &[]);
    eval(&one_dir, &["--samples", "1"]);
    for f in ["metrics.json", "table.md"] {
        assert_eq!(
            std::fs::read(plain_dir.join(f)).unwrap(),
            std::fs::read(one_dir.join(f)).unwrap(),
            "{f} differs with --samples 1"
        );
    }
    let plain = MetricsFile::read(&plain_dir.join("metrics.json")).unwrap();
    assert!(plain.results.iter().all(|r| r.multi.is_none()));

    let four_dir = root.join("four");
    let (printed, four) = eval(&four_dir, &["--samples", "4"]);
    assert!(printed.contains("best-of-N MPJPE"), "{printed}");
    eprintln!("{}", four.table());
    for r in &four.results {
        // The deterministic figures stay those of --samples 1.
        let base = row(&plain, &r.method);
        assert_eq!(
            (r.mpjpe_cm, r.pa_mpjpe_cm, r.f1),
            (base.mpjpe_cm, base.pa_mpjpe_cm, base.f1),
            "{}",
            r.method
        );
        let m = r.multi.as_ref().unwrap();
        assert_eq!(m.samples, N);
        eprintln!(
            "{}: MPJPE {:.4}, best-of-{N} {:.4}, mean {:.4}, PA mean {:.4}, F1 mean {:.4}, \
             diversity {:.4} cm",
            r.method,
            r.mpjpe_cm,
            m.best_of_n_mpjpe_cm,
            m.mean_mpjpe_cm,
            m.mean_pa_mpjpe_cm,
            m.mean_f1,
            m.diversity_cm
        );
        assert!(m.best_of_n_mpjpe_cm <= m.mean_mpjpe_cm, "{r:?}");
        for v in [m.mean_pa_mpjpe_cm, m.mean_f1] {
            assert!(v.is_finite(), "{r:?}");
        }
    }
    for method in ["LatentAct", "HCTDiff"] {
        let m = row(&four, method).multi.as_ref().unwrap();
        assert!(m.drawn && m.diversity_cm > 0.0, "{method}: {m:?}");
        assert!(m.best_of_n_mpjpe_cm < m.mean_mpjpe_cm, "{method}: {m:?}");
    }
    let mean = row(&four, "Action mean");
    let m = mean.multi.as_ref().unwrap();
    assert!(!m.drawn && m.diversity_cm == 0.0, "{m:?}");
    assert_eq!(
        (m.best_of_n_mpjpe_cm, m.mean_mpjpe_cm, m.mean_f1),
        (mean.mpjpe_cm, mean.mpjpe_cm, mean.f1)
    );

    // Recomputed on the host from the per-sample predictions.
    for (method, name) in [
        (Method::LatentAct, "LatentAct"),
        (Method::HctDiff, "HCTDiff"),
    ] {
        let (best, diversity) = host_figures(&ds, &run_dir, method);
        let m = row(&four, name).multi.as_ref().unwrap();
        assert!(
            (best - m.best_of_n_mpjpe_cm).abs() < 1e-9 && (diversity - m.diversity_cm).abs() < 1e-9,
            "{name}: host best {best} diversity {diversity}, reported {m:?}"
        );
    }

    // Seeded streams: the same command, the same file.
    let again = root.join("again");
    eval(&again, &["--samples", "4"]);
    assert_eq!(
        std::fs::read(four_dir.join("metrics.json")).unwrap(),
        std::fs::read(again.join("metrics.json")).unwrap()
    );

    for bad in ["0", "100000", "-3", "many"] {
        let flag = format!("--samples={bad}");
        let o = run(&[
            "eval",
            "--data",
            p(&ds),
            "--preset",
            "tiny",
            "--methods",
            "action-mean",
            "--out",
            p(&root.join("bad")),
            &flag,
        ]);
        let t = text(&o);
        assert!(!o.status.success(), "--samples {bad}: {t}");
        assert!(
            t.contains("invalid value") && t.contains("--samples"),
            "--samples {bad}: {t}"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// Old metrics.json rows (no `multi`) still read.
#[test]
fn metrics_without_sample_figures_still_read() {
    let json = r#"{"preset": "small", "split": "task", "part": "test",
        "results": [{"method": "LatentAct", "setting": "forecast", "variant": "hand",
        "mpjpe_cm": 3.1, "pa_mpjpe_cm": 1.2, "f1": 0.41, "precision": 0.5,
        "recall": 0.35, "clips": 24, "contact_entries": 100}]}"#;
    let m: MetricsFile = serde_json::from_str(json).unwrap();
    assert!(m.results[0].multi.is_none());
    assert!(!m.table().contains("best-of-N"));
}

/// The diversity figure on known samples: clip 1 of two, two points.
#[test]
fn pairwise_distance_of_known_samples() {
    let shifted = |dx: f32, dy: f32| -> Vec<f32> {
        let mut v = vec![0.5f32; 2 * 2 * 3];
        for k in 0..2 {
            v[6 + 3 * k] += dx;
            v[6 + 3 * k + 1] += dy;
        }
        v
    };
    // One pair 5 cm apart at both points.
    let two = [shifted(0.0, 0.0), shifted(0.03, 0.04)];
    assert!((pairwise_distance_cm(&two, 1, 2) - 5.0).abs() < 1e-4);
    assert_eq!(pairwise_distance_cm(&two, 0, 2), 0.0);
    // Offsets 0, 1 and 2 cm: pairs 1, 1 and 2 cm.
    let three = [shifted(0.0, 0.0), shifted(0.01, 0.0), shifted(0.02, 0.0)];
    assert!((pairwise_distance_cm(&three, 1, 2) - 4.0 / 3.0).abs() < 1e-4);
    assert_eq!(pairwise_distance_cm(&three[..1], 1, 2), 0.0);
}
