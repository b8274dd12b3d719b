//! `latentact demo`: synthesise a dataset, train InterCode → Indexer →
//! InterPred → HCTFormer → HCTDiff → LatentAct-Diff on the task-level split
//! with the small preset, evaluate the paper's four methods and the lookup
//! floors in all four settings on the test part, and write a report folder
//! (report.md, metrics.json, table.md, loss curves, Figure-6-style renders).
//!
//! The time promise (default ≤ 15 min, `--quick` ≤ 5 min on 2-core
//! lavapipe) is kept by a wall-clock budget per stage: a stage whose
//! budget is spent stops at that step, validates and checkpoints, and the
//! report says which stages stopped early.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;

use crate::data::{Dataset, SplitKind};
use crate::eval::figure_inputs::FigureInputs;
use crate::eval::paired::{paired_table, PAPER_PAIRS};
use crate::eval::report::Report;
use crate::eval::{all_conditions, HandSkinner};
use crate::model::contact_module::{ContactUnknown, ContactVolume};
use crate::model::registry::{build_predictor, Checkpoints, Method, ModelKind};
use crate::model::{Conditioning, Preset, Setting, Variant};
use crate::render::Rasterizer;
use crate::runtime::Context;

use super::benchmark::{stage_loss_weights, Ablation};
use super::predict::{write_prediction, GroundTruth};
use super::reported_methods;
use super::{checkpoints_in, stage_dir, stage_line, train_stage, Evaluation};
use super::{StagePlan, StageRun};
use crate::synth::World;

/// Sizes and budgets of a demo run. The numbers are first guesses, to be
/// tuned once the models' step times are measured.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoPlan {
    pub clips: usize,
    pub frames: usize,
    pub preset: Preset,
    /// In training order.
    pub stages: Vec<(ModelKind, StagePlan)>,
    /// Test clips rendered as Figure-6 pictures.
    pub renders: usize,
    pub figure_size: u32,
    /// The synthetic world the demo synthesises (docs/synthetic-world.md).
    pub world: World,
    /// A loss left out of every stage (`demo --ablation`; Table 5 at the
    /// demo's budgets).
    pub ablation: Option<Ablation>,
}

fn plan(epochs: u64, seconds: u64) -> StagePlan {
    StagePlan {
        epochs,
        max_steps: None,
        time_budget: Some(Duration::from_secs(seconds)),
        patience: None,
    }
}

/// DDIM steps of the demo's diffusion sampling: 10, not `eval`'s 50. At the
/// small preset one guided 50-step sample of a batch of 32 takes about 30 s
/// (HCTDiff) and 21 s (LatentAct-Diff) on 2-core lavapipe (`bench
/// model/hctdiff_sample`), so 50 steps over the test part's four settings
/// would cost the demo about 14 minutes; 10 cost about 3 (at those step
/// times; the whole evaluation took 345 s in a default run on a machine
/// where the steps ran at half those speeds).
pub const DEMO_SAMPLING_STEPS: usize = 10;

impl DemoPlan {
    /// ≤ 15 minutes on 2-core lavapipe (14 min 39 s measured at 7dfc8bb on
    /// a Zen 5 EPYC): 12 min of training in all, the earlier plan's budgets
    /// (InterCode and HCTFormer 240 s, the Indexer and InterPred 120 s,
    /// HCTDiff 150 s, LatentAct-Diff 120 s; 24.4 min on a machine 3× slower)
    /// scaled by 0.7. HCTFormer (four decoder layers, the official
    /// FeedForward) costs about twice a one-layer stage's step, so it has
    /// InterCode's budget. The diffusion stages are far from converged: the
    /// demo shows the pipeline, the benchmark trains to convergence. No
    /// stage converges in this time (`benchmark --splits task`
    /// needs 10–24 epochs per stage to reach 90% of its val improvement,
    /// docs/model-diagnosis.md item 28). A split in proportion to those
    /// needs (InterCode 464 s, Indexer 74, InterPred 74, HCTFormer 108) was
    /// measured and was worse for both methods on val (LatentAct 8.91 /
    /// 3.57, HCTFormer 8.36 / 3.20, against 7.93 / 3.24 and 8.19 / 3.15
    /// here, forecast with the hand; item 30): far from convergence, the
    /// stages that gain most per second are the short ones, so this split
    /// stays.
    pub fn default_plan() -> DemoPlan {
        DemoPlan {
            clips: 1200,
            frames: 30,
            preset: Preset {
                sampling_steps: DEMO_SAMPLING_STEPS,
                // The official contact module's two choices: on val they
                // helped every method (docs/model-diagnosis.md item 31).
                contact_unknown: ContactUnknown::Volume,
                contact_volume: ContactVolume::Vertices,
                ..Preset::small()
            },
            stages: vec![
                (ModelKind::InterCode, plan(30, 170)),
                (ModelKind::Indexer, plan(30, 85)),
                (ModelKind::InterPred, plan(30, 85)),
                (ModelKind::HctFormer, plan(30, 170)),
                (ModelKind::HctDiff, plan(30, 110)),
                (ModelKind::LatentActDiff, plan(30, 100)),
            ],
            renders: 3,
            figure_size: 160,
            world: World::V2,
            ablation: None,
        }
    }

    /// ≤ 5 minutes (4.6 measured): 130 s of training in all.
    pub fn quick() -> DemoPlan {
        DemoPlan {
            clips: 200,
            stages: vec![
                (ModelKind::InterCode, plan(5, 30)),
                (ModelKind::Indexer, plan(5, 25)),
                (ModelKind::InterPred, plan(5, 25)),
                (ModelKind::HctFormer, plan(5, 20)),
                (ModelKind::HctDiff, plan(5, 15)),
                (ModelKind::LatentActDiff, plan(5, 15)),
            ],
            renders: 1,
            figure_size: 128,
            ..DemoPlan::default_plan()
        }
    }

    /// Drops the diffusion stages (`demo --no-diffusion`): the report then
    /// has no diffusion rows (`reported_methods`).
    pub fn without_diffusion(&mut self) {
        self.stages.retain(|(k, _)| !k.is_diffusion());
    }

    pub fn training_budget(&self) -> Duration {
        self.stages.iter().filter_map(|(_, p)| p.time_budget).sum()
    }
}

impl Default for DemoPlan {
    fn default() -> Self {
        DemoPlan::default_plan()
    }
}

/// Writes a synthetic dataset of `clips` clips of `frames` frames to `out`
/// (replacing an earlier one there), with a progress bar.
pub fn synthesize_dataset(
    ctx: &Arc<Context>,
    asset: &crate::mano::ManoAsset,
    clips: usize,
    frames: usize,
    seed: u64,
    world: World,
    out: &Path,
) -> anyhow::Result<PathBuf> {
    let config = crate::synth::SynthConfig {
        clips,
        frames,
        seed,
        replace: true,
        world,
        // Not read by the demo's own InterCode (the first frame's features),
        // but `benchmark --data` on the demo's data takes the official
        // per-frame input by default.
        frame_features: true,
        ..crate::synth::SynthConfig::default()
    };
    let bar = crate::progress::bar(clips as u64, "synth", "clips");
    let (_, stats) = crate::synth::synthesize(ctx, asset, &config, out, &mut |done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    eprintln!(
        "    {} clips, first frame in contact in {:.1}%, {:.0} contact vertices per contact frame",
        stats.clips,
        100.0 * stats.first_frame_contact_fraction(),
        stats.mean_contact_vertices()
    );
    Ok(out.to_path_buf())
}

fn header(k: usize, n: usize, text: &str) {
    eprintln!("==> [{k}/{n}] {text}");
}

/// Runs the demo into `out`; returns the report's path.
pub fn run_demo(
    ctx: &Arc<Context>,
    plan: &DemoPlan,
    data_dir: Option<&Path>,
    out: &Path,
    seed: u64,
    mano: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let started = Instant::now();
    let n = plan.stages.len() + 3;
    let asset = crate::mano::load_or_procedural(mano)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data_dir = match data_dir {
        Some(d) => {
            header(1, n, &format!("using the dataset at {}", d.display()));
            d.to_path_buf()
        }
        None => {
            let d = out.join("data");
            header(
                1,
                n,
                &format!(
                    "synthesising {} clips of {} frames (world {}) into {}",
                    plan.clips,
                    plan.frames,
                    plan.world,
                    d.display()
                ),
            );
            synthesize_dataset(ctx, &asset, plan.clips, plan.frames, seed, plan.world, &d)?
        }
    };
    let synth_s = started.elapsed().as_secs_f64();
    let data = Dataset::open(&data_dir)?;
    let split = SplitKind::Task;
    let s = data.split(split)?;
    let mut preset = plan.preset.clone();
    preset.frames = data.frames();

    let mut report = Report {
        title: format!(
            "LatentAct demo (preset {}, seed {seed}{})",
            preset.name,
            plan.ablation
                .map(|a| format!(", ablation {}", a.name()))
                .unwrap_or_default()
        ),
        ..Report::default()
    };
    report.dataset = vec![
        format!(
            "{} ({})",
            data_dir.display(),
            crate::train::dataset_hash(&data)
        ),
        format!(
            "{} clips of {} frames ({}); task split: {} train, {} val, {} test",
            data.len(),
            data.frames(),
            match data.manifest.metadata.get("world") {
                Some(w) => format!("synthetic world {w}"),
                None => "no synthetic world recorded".to_string(),
            },
            s.train.len(),
            s.val.len(),
            s.test.len()
        ),
        format!(
            "{} actions, {} objects, {} tasks, {} scenes",
            data.manifest.taxonomy.actions.len(),
            data.manifest.taxonomy.objects.len(),
            data.manifest.taxonomy.tasks.len(),
            data.manifest.taxonomy.scenes.len()
        ),
    ];
    report.notes.push(format!("dataset: {synth_s:.1} s"));
    if let Some(a) = plan.ablation {
        report.notes.push(a.describe().into());
    }
    let ablated: Vec<String> = plan
        .ablation
        .map(|a| a.loss_weights().iter().map(|w| w.to_string()).collect())
        .unwrap_or_default();

    let mut deps = Checkpoints::default();
    for (i, (kind, stage_plan)) in plan.stages.iter().enumerate() {
        header(
            i + 2,
            n,
            &format!(
                "training {} (≤ {} epochs, budget {:?})",
                kind.name(),
                stage_plan.epochs,
                stage_plan.time_budget
            ),
        );
        let run = StageRun {
            preset: &preset,
            data: &data,
            split,
            deps: &deps,
            plan: stage_plan.clone(),
            seed,
            out_dir: stage_dir(out, *kind),
            resume: false,
            batch_size: None,
            lr: None,
            progress: true,
            loss_weights: stage_loss_weights(*kind, &ablated),
            normalize: Default::default(),
            weight_decay: None,
            select_by: None,
            schedule: crate::optim::LrSchedule::Constant,
        };
        let summary = train_stage(ctx, *kind, &run)?;
        eprintln!(
            "    {} steps in {:.1} s, best selection loss {:?}",
            summary.steps,
            summary.elapsed.as_secs_f64(),
            summary.best.map(|b| b.1)
        );
        report.stages.push(stage_line(&summary, out));
        deps = checkpoints_in(out);
    }

    header(
        n - 1,
        n,
        "evaluating the methods and the floors on the task split's test part",
    );
    let eval_start = Instant::now();
    let skinner = HandSkinner::new(ctx, &asset)?;
    let metrics = Evaluation {
        ctx,
        preset: &preset,
        data: &data,
        split,
        part: "test",
        ckpts: &deps,
        conditions: &all_conditions(),
        skinner: &skinner,
    }
    .run(&reported_methods(&deps), out)?;
    report.notes.push(format!(
        "evaluation: {:.1} s",
        eval_start.elapsed().as_secs_f64()
    ));
    eprintln!("{}", metrics.table());
    if let Some(table) = paired_table(&metrics.results, &PAPER_PAIRS) {
        report
            .sections
            .push(("Paired differences on the test part".into(), table));
    }
    report.metrics.push(metrics);

    header(n, n, "rendering predictions and writing the report");
    let rasterizer = Rasterizer::new(ctx)?;
    let mut latentact = build_predictor(ctx, Method::LatentAct, &preset, &data, &deps)?;
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    for &clip in s.test.iter().take(plan.renders) {
        let batch = data.batch(&[clip]);
        let pred = latentact.predict(&batch, cond)?;
        crate::eval::check_prediction(&pred, &batch, "demo render")?;
        let dir = out.join("renders").join(format!("clip_{clip:05}"));
        let inputs = FigureInputs::from_clip(&data, &batch, cond, Some(Method::LatentAct.name()));
        let files = write_prediction(
            &rasterizer,
            &skinner,
            &pred,
            0,
            Some(GroundTruth {
                trajectory: &batch.trajectory,
                contacts: &batch.contacts,
            }),
            &inputs,
            &dir,
            "ply",
            plan.figure_size,
        )?;
        let task = data.manifest.taxonomy.task_name(batch.labels[0].task);
        let rel = files
            .figure
            .strip_prefix(out)
            .unwrap_or(&files.figure)
            .display()
            .to_string();
        report.renders.push((
            format!("Test clip {clip} ({task}), LatentAct, forecast with hand"),
            rel,
        ));
    }
    let stopped: Vec<&str> = report
        .stages
        .iter()
        .filter(|l| l.stop == "time budget")
        .map(|l| l.model.as_str())
        .collect();
    report.notes.push(format!(
        "training budget {:.0} s over {} stages (each stage stops when its wall-clock budget \
         is spent, validating and checkpointing then, so the demo keeps its time on slower \
         machines); stopped by the budget: {}",
        plan.training_budget().as_secs_f64(),
        plan.stages.len(),
        if stopped.is_empty() {
            "none".to_string()
        } else {
            stopped.join(", ")
        }
    ));
    report.notes.push(
        "no stage converges in the demo's time: `benchmark` trains each stage to convergence \
         (10–24 epochs to 90% of its val improvement on this world; docs/model-diagnosis.md \
         items 28 and 30, where a split in proportion to those needs did worse on val than the \
         default plan's). The demo takes the official contact module (a learned 16³ volume \
         in place of a missing contact's heatmap, a Gaussian at every contact vertex), which \
         helped every method on val (item 31). The benchmark also takes official choices \
         where the demo keeps ours: one model per setting (the demo: one for all four, for \
         its time), the contact mask (`contact_unknown_frames=0`) and InterCode's dead codes \
         reset to the batch's first rows (the demo: random rows; neither helped on the \
         demo's base on val, item 35), each frame's own image \
         features in InterCode's decoder (the demo: the first frame's, which did better on \
         val, item 32), and the goal image summed into the first image's input (the demo: a \
         goal input of its own)"
            .into(),
    );
    if plan.stages.iter().any(|(k, _)| k.is_diffusion()) {
        report.notes.push(format!(
            "HCTDiff and LatentAct-Diff: one seeded sample per clip, DDIM with {} steps at \
             guidance 2.5 (`eval` samples with 50 by default; `--sampling-steps` sets it)",
            preset.sampling_steps
        ));
    }
    report
        .notes
        .push(format!("total: {:.1} s", started.elapsed().as_secs_f64()));
    report.write(out)
}
