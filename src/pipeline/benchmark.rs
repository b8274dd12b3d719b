//! `latentact benchmark`: the full Table-1 grid — for each split, the six
//! stages trained on its train part (InterCode, Indexer, InterPred,
//! HCTFormer, HCTDiff, LatentAct-Diff), and the paper's four methods, the
//! lookup floors and the two oracles evaluated in all four settings on its val part
//! (`<split>/val/`, where choices are made, with the Indexer's per-quantizer
//! statistics) and its test part (`<split>/`, for the record). Resumable: a
//! stage whose best checkpoint exists is skipped, and so is an evaluation
//! whose metrics.json exists (delete them to redo). An ablation (Table 5:
//! `--ablation no-contact`) trains the whole grid again into
//! `<out>/<ablation>/`, so that it never resumes from the full models.
//! By default every stage after InterCode is trained once per setting, as
//! the official code does (`SettingModels::PerSetting`): its models and
//! metrics go to `<split>/<setting>/`, and the split's report merges them.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;

use crate::choice::Choice;
use crate::data::{Dataset, SplitKind};
use crate::eval::paired::{paired_table, PAPER_PAIRS};
use crate::eval::report::{Report, StageLine};
use crate::eval::{all_conditions, HandSkinner, MetricsFile};
use crate::model::inputs::TrainedFor;
use crate::model::registry::Checkpoints;
use crate::model::registry::ModelKind;
use crate::model::Preset;
use crate::runtime::Context;
use crate::train;

use crate::model::registry::Method;

use super::REPORTED_METHODS;
use super::{checkpoints_in, stage_dir, stage_line, train_stage, Evaluation};
use super::{StagePlan, StageRun};

/// The loss settings where the benchmark takes the official behaviour over
/// the trainer's default (docs/rvq.md): the contact BCE masked to the
/// frames with a known contact, as `vq_trainer.py` has it.
pub const BENCHMARK_LOSS_WEIGHTS: [&str; 1] = ["contact_unknown_frames=0"];

/// A loss left out of every stage of the benchmark (the paper's ablations).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ablation {
    /// Table 5: no contact-map loss (its weight 0 in every stage that has
    /// one; the Indexer's loss is its cross-entropy alone).
    NoContact,
}

impl Ablation {
    /// Every ablation.
    pub const ALL: [Ablation; 1] = [Ablation::NoContact];

    /// The name on the command line and of its output folder.
    pub fn name(self) -> &'static str {
        match self {
            Ablation::NoContact => "no-contact",
        }
    }

    /// The ablation called `name`, or an error listing them.
    pub fn parse(name: &str) -> anyhow::Result<Ablation> {
        Ablation::ALL
            .into_iter()
            .find(|a| a.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Ablation::ALL.iter().map(|a| a.name()).collect();
                anyhow::anyhow!("unknown ablation {name:?}; known: {}", names.join(", "))
            })
    }

    /// The loss weights it sets, after the benchmark's own.
    pub fn loss_weights(self) -> &'static [&'static str] {
        match self {
            Ablation::NoContact => &["contact=0"],
        }
    }

    /// The report's note on the ablation.
    pub fn describe(self) -> &'static str {
        match self {
            Ablation::NoContact => {
                "Ablation no-contact (Table 5): every stage trained without the contact-map loss \
                 (weight 0); the contact F1 then shows what an untrained contact head gives."
            }
        }
    }
}

/// The loss-weight overrides a stage takes from a run's `weights`: none for
/// the Indexer, whose loss is its cross-entropy alone (it has no trajectory
/// weights to set).
pub fn stage_loss_weights(kind: ModelKind, weights: &[String]) -> Vec<String> {
    if kind == ModelKind::Indexer {
        Vec::new()
    } else {
        weights.to_vec()
    }
}

/// The benchmark's rows: every report's, plus the two diagnostics that
/// locate a gap between the stages: InterCode's reconstruction of the true
/// trajectory and InterPred fed its true codes (both oracles).
pub fn benchmark_methods() -> Vec<Method> {
    let mut m = REPORTED_METHODS.to_vec();
    m.extend(ORACLES);
    m
}

/// The rows that read the true trajectory, after the reported ones.
const ORACLES: [Method; 2] = [Method::Reconstruction, Method::InterPredTrueCodes];

/// `benchmark_methods` less the diffusion rows whose checkpoint `ckpts`
/// lacks (a run with `--no-diffusion`).
fn group_methods(ckpts: &Checkpoints) -> Vec<Method> {
    let mut m = super::reported_methods(ckpts);
    m.extend(ORACLES);
    m
}

/// The metrics of `methods` on `part` in `dir`: what `dir/metrics.json`
/// already holds, with the methods it lacks evaluated and merged in (a
/// rerun after `--no-diffusion` adds the diffusion rows only), in the order
/// of `methods`. A row without per-clip figures (a file from before they
/// were kept) counts as missing, so the paired comparisons can be made.
fn completed_metrics(
    job: &Evaluation,
    methods: &[Method],
    dir: &Path,
) -> anyhow::Result<MetricsFile> {
    let mpath = dir.join(MetricsFile::FILE);
    let existing = if mpath.is_file() {
        let mut f = MetricsFile::read(&mpath)?;
        f.results.retain(|r| !r.per_clip.is_empty());
        Some(f)
    } else {
        None
    };
    let has = |m: &Method| {
        existing
            .as_ref()
            .is_some_and(|f| f.results.iter().any(|r| r.method == m.name()))
    };
    let missing: Vec<Method> = methods.iter().copied().filter(|m| !has(m)).collect();
    if missing.is_empty() {
        eprintln!(
            "==> {}: metrics.json has every method, skipped",
            mpath.display()
        );
        if let Some(f) = existing {
            return Ok(f);
        }
    }
    eprintln!(
        "==> {} / evaluating {} on {}",
        job.split.name(),
        missing
            .iter()
            .map(|m| m.name())
            .collect::<Vec<_>>()
            .join(", "),
        job.part
    );
    let new = job.run(&missing, dir)?;
    let Some(mut file) = existing.filter(|f| !f.results.is_empty()) else {
        return Ok(new);
    };
    file.results.extend(new.results);
    let rank = |name: &str| methods.iter().position(|m| m.name() == name);
    file.results
        .sort_by_key(|r| rank(&r.method).unwrap_or(usize::MAX));
    file.write(&mpath)?;
    crate::tensor_io::write_atomic(&dir.join("table.md"), file.table().as_bytes())?;
    Ok(file)
}

/// One model per method for all four settings, or one per setting.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SettingModels {
    /// The official code: an Indexer, an InterPred and each baseline per
    /// setting (`--only_first`, `--interpolate`, `--use_inpaint`), beside
    /// one InterCode; each is evaluated in its own setting.
    #[default]
    PerSetting,
    /// OUR CHOICE (the demo's): one model per method, trained on all four.
    Shared,
}

impl Choice for SettingModels {
    const ALL: &'static [SettingModels] = &[SettingModels::PerSetting, SettingModels::Shared];
    const WHAT: &'static str = "a choice of models";

    fn name(self) -> &'static str {
        match self {
            SettingModels::PerSetting => "per-setting",
            SettingModels::Shared => "shared",
        }
    }
}

impl SettingModels {
    /// The report's note.
    pub fn describe(self) -> &'static str {
        match self {
            SettingModels::PerSetting => {
                "One model per setting, as the official code trains them: every stage after \
                 InterCode is trained four times (RUN/<setting>/<model>), once per setting, and \
                 each setting is scored with its own models."
            }
            SettingModels::Shared => {
                "One model per method for all four settings (ours, the demo's): each training \
                 sample draws its setting and variant."
            }
        }
    }

    /// The (training setting, run folder) of each group of models under `run`,
    /// forecast with the hand first.
    pub fn groups(self, run: &Path) -> Vec<(TrainedFor, PathBuf)> {
        match self {
            SettingModels::Shared => vec![(TrainedFor::All, run.to_path_buf())],
            SettingModels::PerSetting => TrainedFor::ALL
                .iter()
                .copied()
                .filter(|t| *t != TrainedFor::All)
                .map(|t| (t, run.join(t.name())))
                .collect(),
        }
    }
}

/// `<stage>/finished.json`: the stage's report line, written when it ended
/// by the plan's rules. A rerun skips such a stage; a `best.safetensors`
/// alone may be a stage that was cut off, which the rerun resumes.
const FINISHED: &str = "finished.json";

/// The report line of the finished stage in `dir`, or None when it is to
/// be trained (from the start, or resumed from its last checkpoint). A
/// folder from before `FINISHED` counts as finished when its history shows
/// a rule of `plan` ended it: the epoch cap, the step limit or `patience`
/// validations since the best.
pub fn finished_stage(dir: &Path, plan: &StagePlan) -> anyhow::Result<Option<StageLine>> {
    let marker = dir.join(FINISHED);
    if marker.is_file() {
        let text = std::fs::read_to_string(&marker)
            .with_context(|| format!("reading {}", marker.display()))?;
        let line = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a stage's report line", marker.display()))?;
        return Ok(Some(line));
    }
    if !dir.join(train::BEST).is_file() {
        return Ok(None);
    }
    let hist = dir.join(train::LossHistory::FILE);
    let last = dir.join(train::LAST);
    if !hist.is_file() || !last.is_file() {
        // Checkpoints without a history (copied in): nothing to resume from.
        return Ok(Some(StageLine {
            stop: "skipped (exists)".into(),
            ..StageLine::default()
        }));
    }
    let history = train::LossHistory::read(&hist)?;
    let (steps, epochs) = (
        history.train.last().map_or(0, |r| r.step),
        history.val.last().map_or(0, |v| v.epoch),
    );
    let bytes = crate::checkpoint::read_bytes(&last)?;
    let (_, meta) = crate::checkpoint::read_header(&bytes, &last)?;
    let best_step: Option<u64> = meta.get("extra.best_step").and_then(|s| s.parse().ok());
    let since_best = history
        .val
        .iter()
        .filter(|v| best_step.is_none_or(|b| v.step > b))
        .count() as u64;
    let stop = if epochs >= plan.epochs {
        "epochs"
    } else if plan.max_steps.is_some_and(|m| steps >= m) {
        "step limit"
    } else if plan.patience.is_some_and(|p| since_best >= p) {
        "plateau"
    } else {
        return Ok(None);
    };
    Ok(Some(StageLine {
        steps,
        epochs,
        stop: format!("{stop} (from its history)"),
        final_train: history.train.last().map(|r| r.total),
        ..StageLine::default()
    }))
}

/// The checkpoints of a group's models, with the split's one InterCode.
fn group_checkpoints(run: &Path, group: &Path) -> Checkpoints {
    let mut c = checkpoints_in(group);
    if c.intercode.is_none() {
        c.intercode = checkpoints_in(run).intercode;
    }
    c
}

/// Runs the grid over `splits` into `out/<split>/` (with an ablation,
/// `out/<ablation>/<split>/`); returns the combined report's path
/// (`report.md` there).
#[allow(clippy::too_many_arguments)]
pub fn run_benchmark(
    ctx: &Arc<Context>,
    data_dir: &Path,
    splits: &[SplitKind],
    preset: &Preset,
    plan: &StagePlan,
    seed: u64,
    mano: Option<&Path>,
    ablation: Option<Ablation>,
    settings: SettingModels,
    diffusion: bool,
    out: &Path,
) -> anyhow::Result<PathBuf> {
    let out = &match ablation {
        Some(a) => out.join(a.name()),
        None => out.to_path_buf(),
    };
    let mut loss_weights: Vec<String> = BENCHMARK_LOSS_WEIGHTS
        .iter()
        .map(|w| w.to_string())
        .collect();
    if let Some(a) = ablation {
        loss_weights.extend(a.loss_weights().iter().map(|w| w.to_string()));
    }
    let data = Dataset::open(data_dir)?;
    let mut preset = preset.clone();
    preset.frames = data.frames();
    super::check_intercode_images(&preset, &data)?;
    if settings == SettingModels::Shared {
        super::warn_goal_sum_in_shared_models(&preset, "--models shared");
    }
    let asset = crate::mano::load_or_procedural(mano)?;
    let skinner = HandSkinner::new(ctx, &asset)?;
    let mut report = Report {
        title: format!(
            "LatentAct benchmark (preset {}, seed {seed}{})",
            preset.name,
            ablation
                .map(|a| format!(", ablation {}", a.name()))
                .unwrap_or_default()
        ),
        dataset: vec![format!(
            "{} ({} clips of {} frames, {})",
            data_dir.display(),
            data.len(),
            data.frames(),
            train::dataset_hash(&data)
        )],
        notes: vec![format!(
            "Loss settings taken from the official code over the trainer's defaults: {}.",
            BENCHMARK_LOSS_WEIGHTS.join(", ")
        )],
        ..Report::default()
    };
    if let Some(a) = ablation {
        report.notes.push(a.describe().into());
    }
    report.notes.push(format!(
        "InterCode's dead codes are reset to {} batch rows.",
        preset.dead_code_reset.describe()
    ));
    report.notes.push(format!(
        "Clips without a contact point: {}. The contact heatmap: {}.",
        preset.contact_unknown.describe(),
        preset.contact_volume.describe()
    ));
    report.notes.push(format!(
        "InterCode's decoder reads {} while InterCode trains. The interpolation setting's goal \
         image: {}.",
        preset.intercode_images.describe(),
        preset.goal_input.describe()
    ));
    report.notes.push(if diffusion {
        format!(
            "HCTDiff and LatentAct-Diff: one seeded sample per clip, DDIM with {} steps at \
             guidance 2.5.",
            preset.sampling_steps
        )
    } else {
        "HCTDiff and LatentAct-Diff were left out (--no-diffusion).".into()
    });
    report.notes.push(settings.describe().into());
    for &split in splits {
        let run = out.join(split.name());
        let kinds = ModelKind::BENCHMARKED
            .into_iter()
            .filter(|k| diffusion || !k.is_diffusion());
        for kind in kinds {
            let groups = if kind == ModelKind::InterCode {
                vec![(TrainedFor::All, run.clone())]
            } else {
                settings.groups(&run)
            };
            for (trained_for, group) in groups {
                let dir = stage_dir(&group, kind);
                let label = match trained_for {
                    TrainedFor::All => split.name().to_string(),
                    one => format!("{}, {}", split.name(), one.name()),
                };
                if let Some(mut line) = finished_stage(&dir, plan)? {
                    eprintln!("==> {label} / {}: finished, skipped", kind.name());
                    line.model = format!("{} ({label})", kind.name());
                    if !line.stop.starts_with("skipped") {
                        line.stop = format!("{}; skipped", line.stop);
                    }
                    report.stages.push(line);
                    continue;
                }
                eprintln!("==> {label} / training {}", kind.name());
                let deps = group_checkpoints(&run, &group);
                let stage_preset = Preset {
                    trained_for,
                    ..preset.clone()
                };
                let sr = StageRun {
                    preset: &stage_preset,
                    data: &data,
                    split,
                    deps: &deps,
                    plan: plan.clone(),
                    seed,
                    out_dir: dir.clone(),
                    resume: true,
                    batch_size: None,
                    lr: None,
                    progress: true,
                    loss_weights: stage_loss_weights(kind, &loss_weights),
                    normalize: Default::default(),
                    weight_decay: None,
                    select_by: None,
                    schedule: crate::optim::LrSchedule::Constant,
                };
                let s = train_stage(ctx, kind, &sr)?;
                let mut line = stage_line(&s, out);
                line.model = format!("{} ({label})", kind.name());
                let text = serde_json::to_string_pretty(&line)?;
                crate::tensor_io::write_atomic(&dir.join(FINISHED), text.as_bytes())?;
                report.stages.push(line);
            }
        }
        for part in ["val", "test"] {
            // Each group's models answer for the settings they were trained for.
            let mut merged: Option<MetricsFile> = None;
            for (trained_for, group) in settings.groups(&run) {
                let dir = if part == "val" {
                    group.join("val")
                } else {
                    group.clone()
                };
                let conditions = match trained_for {
                    TrainedFor::All => all_conditions(),
                    TrainedFor::One(s, v) => vec![(s, v)],
                };
                let mut ckpts = group_checkpoints(&run, &group);
                if !diffusion {
                    // A diffusion checkpoint here may be a stage cut off
                    // half-way: --no-diffusion reports no diffusion row.
                    (ckpts.hctdiff, ckpts.latentact_diff) = (None, None);
                }
                let job = Evaluation {
                    ctx,
                    preset: &preset,
                    data: &data,
                    split,
                    part,
                    ckpts: &ckpts,
                    conditions: &conditions,
                    skinner: &skinner,
                };
                let metrics = completed_metrics(&job, &group_methods(&ckpts), &dir)?;
                merged = Some(match merged {
                    None => metrics,
                    Some(mut m) => {
                        m.results.extend(metrics.results);
                        m
                    }
                });
            }
            if let Some(m) = &merged {
                if let Some(table) = paired_table(&m.results, &PAPER_PAIRS) {
                    report.sections.push((
                        format!("Paired differences: {} split, {part} part", split.name()),
                        table,
                    ));
                }
            }
            report.metrics.extend(merged);
        }
        // The Indexer's statistics are of the forecast setting with the hand.
        let (_, stats_group) = settings.groups(&run).remove(0);
        let stats = super::write_indexer_stats(
            ctx,
            &preset,
            &data,
            split,
            "val",
            &group_checkpoints(&run, &stats_group),
            &stats_group.join("val"),
        )?;
        report.sections.push((
            format!("The Indexer per quantizer: {} split", split.name()),
            stats,
        ));
    }
    report.notes.push(
        "The val tables decide; the test tables are for the record. \"InterCode recon\" and \
         \"InterPred on true codes\" read the true trajectory (oracles: the two-stage route's \
         ceilings through InterCode's decoder and through InterPred)."
            .into(),
    );
    report.write(out)
}
