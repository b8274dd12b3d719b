//! The generic trainer (SPEC §7): any `Stage` on the train part of a split,
//! with validation, best/last checkpoints, exact resume, divergence
//! detection, a progress bar and loss curves.
//!
//! Files in `out_dir`:
//!
//! ```text
//! last.safetensors   parameters + AdamW moments + step + RNG, after every
//!                    epoch (and when a step/time limit stops the run)
//! best.safetensors   the state with the lowest val criterion so far: the
//!                    val term `select_by` names where the stage reports
//!                    it, else the val total (the epoch-mean train total
//!                    when the val part is empty)
//! history.json       every step's train terms and every validation
//! loss.csv, loss.png the same as a table and a chart
//! .latentact.lock    held while a run lasts (its pid): one run per folder
//! ```
//!
//! Every file is written to a temporary name and renamed; `best` is
//! written before `last`, so the best step that `last` names is always in
//! `best` (a kill between the two leaves `best` one save ahead, and the
//! resumed run writes that same state again). Checkpoints carry a content
//! hash, verified when they are loaded.
//!
//! Resume restores parameters, optimiser, step, epoch, position inside the
//! epoch and the device RNG from `last.safetensors`, and the history from
//! `history.json`; batches come in an order that depends only on
//! (seed, epoch), so a resumed run continues exactly as an uninterrupted
//! one. A non-finite loss or a step loss far above the running median stops
//! the run with `Diverged` before anything is written, so the checkpoints
//! on disk stay the last good ones.

pub mod history;
pub mod plot;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::checkpoint::{self, CheckpointInfo, Storage};
use crate::data::{fnv1a64, Dataset};
use crate::model::{Stage, StepReport};
use crate::nn::Mode;
use crate::optim::{AdamW, AdamWConfig, LrSchedule};

pub use history::{LossHistory, StepRecord, ValRecord};

pub const LAST: &str = "last.safetensors";
pub const BEST: &str = "best.safetensors";
pub const LOSS_CSV: &str = "loss.csv";
pub const LOSS_PNG: &str = "loss.png";

/// When a step counts as diverged.
#[derive(Clone, Debug, PartialEq)]
pub struct DivergenceGuard {
    /// A step total above factor × the running median diverges.
    pub factor: f32,
    /// Steps in the running median.
    pub window: usize,
    /// Steps seen before the median test applies (early losses move fast).
    pub warmup: usize,
}

impl Default for DivergenceGuard {
    fn default() -> Self {
        DivergenceGuard {
            factor: 50.0,
            window: 100,
            warmup: 20,
        }
    }
}

#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Passes over the train part.
    pub epochs: u64,
    /// Stop after this many optimisation steps in all (None: no limit).
    pub max_steps: Option<u64>,
    pub batch_size: usize,
    /// AdamW settings; `adamw.lr` is the base rate the schedule scales.
    pub adamw: AdamWConfig,
    pub schedule: LrSchedule,
    /// Seeds the batch order (seed + epoch) and the device RNG stream.
    pub seed: u64,
    pub out_dir: PathBuf,
    /// Validate every this many epochs (and always at the end).
    pub val_every: u64,
    /// Continue from `out_dir/last.safetensors` when it exists.
    pub resume: bool,
    /// Stop at the first step after this much wall-clock training time
    /// (validating and checkpointing then), so a run keeps a time promise.
    pub time_budget: Option<Duration>,
    /// Early stopping: end the run once this many validations in a row
    /// have not improved on the best one (a plateau). None: no early stop.
    pub patience: Option<u64>,
    pub divergence: DivergenceGuard,
    /// Draw a progress bar on stderr (hidden when stderr is no terminal).
    pub progress: bool,
    /// Free-form checkpoint metadata (preset, dependencies ...).
    pub info: BTreeMap<String, String>,
    /// The val loss term that picks `best.safetensors` (None, or a term the
    /// stage does not report: the val total).
    pub select_by: Option<String>,
}

impl TrainConfig {
    pub fn new(out_dir: impl Into<PathBuf>) -> TrainConfig {
        TrainConfig {
            epochs: 1,
            max_steps: None,
            batch_size: 32,
            adamw: AdamWConfig::default(),
            schedule: LrSchedule::Constant,
            seed: 0,
            out_dir: out_dir.into(),
            val_every: 1,
            resume: false,
            time_budget: None,
            patience: None,
            divergence: DivergenceGuard::default(),
            progress: true,
            info: BTreeMap::new(),
            select_by: None,
        }
    }
}

/// Why the run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// All epochs done.
    Epochs,
    /// `max_steps` reached.
    StepLimit,
    /// `time_budget` spent.
    TimeBudget,
    /// `patience` validations in a row without a new best.
    Plateau,
}

#[derive(Clone, Debug)]
pub struct TrainSummary {
    pub model: String,
    /// Steps in all, including those before a resume.
    pub steps: u64,
    /// Steps this call ran.
    pub new_steps: u64,
    pub epochs_done: u64,
    pub elapsed: Duration,
    pub stop: StopReason,
    pub final_train: Option<f32>,
    pub final_val: Option<f32>,
    /// Lowest selection loss and its step.
    pub best: Option<(u64, f32)>,
    pub best_path: PathBuf,
    pub last_path: PathBuf,
    pub csv_path: PathBuf,
    pub png_path: PathBuf,
    pub history: LossHistory,
}

/// A run stopped because its loss went non-finite or exploded.
#[derive(Debug)]
pub struct Diverged {
    pub model: String,
    pub step: u64,
    pub epoch: u64,
    pub total: f32,
    pub median: Option<f32>,
    /// The checkpoint left on disk, if one was written before.
    pub last_good: Option<PathBuf>,
}

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "training of {} diverged at step {} (epoch {}): total loss {}",
            self.model, self.step, self.epoch, self.total
        )?;
        if let Some(m) = self.median {
            write!(f, " against a running median of {m}")?;
        }
        match &self.last_good {
            Some(p) => write!(
                f,
                "; stopped without saving, the last good checkpoint is {} \
                 (lower --lr or resume from it)",
                p.display()
            ),
            None => write!(f, "; no checkpoint had been written yet (lower --lr)"),
        }
    }
}

impl std::error::Error for Diverged {}

/// A short fingerprint of a dataset's contents: FNV-1a over its shard
/// checksums and clip count.
pub fn dataset_hash(data: &Dataset) -> String {
    let mut s = format!("{}:", data.manifest.num_clips);
    for sh in &data.manifest.shards {
        s.push_str(&sh.fnv1a64);
    }
    format!("{:016x}", fnv1a64(s.as_bytes()))
}

/// Where a run is; saved in the checkpoint's extra metadata.
struct Position {
    step: u64,
    epoch: u64,
    batch_in_epoch: u64,
}

/// Trains `stage` on `train_clips` of `data`, validating on `val_clips`.
pub fn train(
    stage: &mut dyn Stage,
    data: &Dataset,
    train_clips: &[u32],
    val_clips: &[u32],
    cfg: &TrainConfig,
) -> anyhow::Result<TrainSummary> {
    let model = stage.name().to_string();
    if train_clips.is_empty() {
        bail!("training {model}: the train part has no clips");
    }
    if cfg.batch_size == 0 || cfg.epochs == 0 || cfg.val_every == 0 {
        bail!(
            "training {model}: batch size ({}), epochs ({}) and val_every ({}) must be positive",
            cfg.batch_size,
            cfg.epochs,
            cfg.val_every
        );
    }
    let _lock = crate::lock::DirLock::acquire(&cfg.out_dir, &format!("train {model}"))?;
    remove_stale_temporaries(&cfg.out_dir);
    let last_path = cfg.out_dir.join(LAST);
    let best_path = cfg.out_dir.join(BEST);
    let history_path = cfg.out_dir.join(LossHistory::FILE);
    let hash = dataset_hash(data);
    let drop_last = false;
    let per_epoch = train_clips.len().div_ceil(cfg.batch_size) as u64;

    let mut opt = AdamW::new(cfg.adamw.clone());
    let mut mode = Mode::train((cfg.seed ^ (cfg.seed >> 32)) as u32);
    let mut pos = Position {
        step: 0,
        epoch: 0,
        batch_in_epoch: 0,
    };
    let mut history = LossHistory::default();
    let mut best: Option<(u64, f32)> = None;
    let mut last_good: Option<PathBuf> = None;

    if cfg.resume && last_path.exists() {
        let info =
            checkpoint::load_model(&last_path, &stage.params().tensors, Some(&mut opt), &model)
                .with_context(|| format!("resuming {model} from {}", last_path.display()))?;
        let get = |k: &str| -> anyhow::Result<&String> {
            info.extra.get(k).ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: no {k:?} in the checkpoint metadata; not written by this trainer",
                    last_path.display()
                )
            })
        };
        let num = |k: &str| -> anyhow::Result<u64> {
            get(k)?
                .parse()
                .with_context(|| format!("{}: metadata {k:?} is not a number", last_path.display()))
        };
        let expect = |k: &str, want: &str| -> anyhow::Result<()> {
            let have = get(k)?;
            if have != want {
                bail!(
                    "cannot resume from {}: it was written with {k} = {have}, this run has {want} \
                     (pass the original settings, or train into a new --out)",
                    last_path.display()
                );
            }
            Ok(())
        };
        expect("model", &model)?;
        expect("dataset_hash", &hash)?;
        expect("batch_size", &cfg.batch_size.to_string())?;
        expect("seed", &cfg.seed.to_string())?;
        // Newer settings: checked where both the checkpoint and the run name one.
        for k in [
            "trained_for",
            "contact_unknown",
            "contact_volume",
            "intercode_images",
            "goal_input",
        ] {
            if info.extra.contains_key(k) {
                if let Some(want) = cfg.info.get(k) {
                    expect(k, want)?;
                }
            }
        }
        pos = Position {
            step: info.step,
            epoch: num("epoch")?,
            batch_in_epoch: num("batch_in_epoch")?,
        };
        if pos.batch_in_epoch >= per_epoch {
            bail!(
                "{}: metadata batch_in_epoch = {} but an epoch has {per_epoch} batches",
                last_path.display(),
                pos.batch_in_epoch
            );
        }
        mode.rng.state = info.rng;
        if history_path.exists() {
            history = LossHistory::read(&history_path)?;
            history.truncate_to(pos.step);
        }
        if info.extra.contains_key("best_step") {
            let b = num("best_step")?;
            let v: f32 = get("best_loss")?.parse().with_context(|| {
                format!(
                    "{}: metadata best_loss is not a number",
                    last_path.display()
                )
            })?;
            check_best(&best_path, b, pos.step, &model)?;
            best = Some((b, v));
        }
        last_good = Some(last_path.clone());
    }

    let planned = (cfg.epochs * per_epoch).min(cfg.max_steps.unwrap_or(u64::MAX));
    let bar = progress_bar(cfg.progress, &model, planned, pos.step);
    let started = Instant::now();
    let start_step = pos.step;
    let mut recent: Vec<f32> = history
        .train
        .iter()
        .rev()
        .take(cfg.divergence.window)
        .map(|r| r.total)
        .rev()
        .collect();
    let mut stop = StopReason::Epochs;
    let mut final_val = None;

    while pos.epoch < cfg.epochs {
        if cfg.max_steps.is_some_and(|m| pos.step >= m) {
            stop = StopReason::StepLimit;
            break;
        }
        let order_seed = cfg.seed.wrapping_add(pos.epoch);
        let mut halted = None;
        let mut epoch_sum = 0.0f64;
        let mut epoch_n = 0usize;
        for batch in data
            .batches(train_clips, cfg.batch_size, Some(order_seed), drop_last)
            .skip(pos.batch_in_epoch as usize)
        {
            if cfg.max_steps.is_some_and(|m| pos.step >= m) {
                halted = Some(StopReason::StepLimit);
                break;
            }
            let lr = cfg.schedule.lr(cfg.adamw.lr, pos.step + 1);
            let report = stage
                .train_step(&batch, &mut opt, lr, &mut mode)
                .with_context(|| format!("{model} train step {}", pos.step + 1))?;
            let median = running_median(&recent);
            let exploded = recent.len() >= cfg.divergence.warmup
                && median.is_some_and(|m| report.total > cfg.divergence.factor * m);
            if !report.total.is_finite() || exploded {
                bar.abandon_with_message(format!("diverged at step {}", pos.step + 1));
                return Err(Diverged {
                    model,
                    step: pos.step + 1,
                    epoch: pos.epoch,
                    total: report.total,
                    median: if exploded { median } else { None },
                    last_good,
                }
                .into());
            }
            pos.step += 1;
            pos.batch_in_epoch += 1;
            recent.push(report.total);
            if recent.len() > cfg.divergence.window {
                recent.remove(0);
            }
            epoch_sum += report.total as f64 * batch.len() as f64;
            epoch_n += batch.len();
            bar.set_position(pos.step);
            bar.set_message(step_message(&report, pos.epoch));
            history
                .train
                .push(StepRecord::new(pos.step, pos.epoch, lr, &report));
            if cfg
                .time_budget
                .is_some_and(|budget| started.elapsed() >= budget)
            {
                halted = Some(StopReason::TimeBudget);
                break;
            }
        }
        if halted.is_none() {
            pos.epoch += 1;
            pos.batch_in_epoch = 0;
        } else if pos.batch_in_epoch as usize >= per_epoch as usize {
            // The limit fell on the epoch's last batch: the epoch is done.
            pos.epoch += 1;
            pos.batch_in_epoch = 0;
        }
        let at_end = halted.is_some()
            || pos.epoch >= cfg.epochs
            || cfg.max_steps.is_some_and(|m| pos.step >= m);
        if pos.step == start_step {
            if let Some(h) = halted {
                stop = h;
                break;
            }
        }
        // Validate at epoch boundaries every `val_every` epochs and at the end.
        let mut criterion = None;
        if at_end || (halted.is_none() && pos.epoch.is_multiple_of(cfg.val_every)) {
            if val_clips.is_empty() {
                if epoch_n > 0 {
                    criterion = Some((epoch_sum / epoch_n as f64) as f32);
                }
            } else {
                bar.set_message(format!("validating on {} clips", val_clips.len()));
                let v = validate(stage, data, val_clips, cfg.batch_size)?;
                if !v.total.is_finite() {
                    bar.abandon_with_message("validation loss is not finite");
                    return Err(Diverged {
                        model,
                        step: pos.step,
                        epoch: pos.epoch,
                        total: v.total,
                        median: None,
                        last_good,
                    }
                    .into());
                }
                if history.val.is_empty() {
                    if let Some(term) = cfg.select_by.as_deref() {
                        if !v.terms.iter().any(|(k, _)| k == term) {
                            eprintln!(
                                "{model}: best checkpoint by the val total (its val terms, {}, \
                                 have no {term:?})",
                                v.terms
                                    .iter()
                                    .map(|(k, _)| k.as_str())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            );
                        }
                    }
                }
                criterion = Some(selection_criterion(&v, cfg.select_by.as_deref()));
                final_val = Some(v.total);
                history.val.push(ValRecord {
                    step: pos.step,
                    epoch: pos.epoch,
                    total: v.total,
                    terms: v.terms,
                });
            }
        }
        let improved = criterion.is_some_and(|c| best.is_none_or(|(_, b)| c < b));
        if improved {
            best = Some((pos.step, criterion.unwrap()));
        }
        let plateau = halted.is_none()
            && !at_end
            && cfg
                .patience
                .is_some_and(|p| validations_since_best(&history, best) >= p);
        let info = checkpoint_info(cfg, &model, &hash, data, &pos, &mode, best);
        history.write(&history_path)?;
        // Best before last: `last` names its best step, so that step must
        // be in `best.safetensors` before `last` says so. A kill between
        // the two leaves `best` one save ahead of `last`; a resume from
        // `last` replays to that step and writes the same state again.
        if improved {
            checkpoint::save(
                &best_path,
                &stage.params().tensors,
                Some(&opt),
                &info,
                Storage::F32,
            )?;
        }
        checkpoint::save(
            &last_path,
            &stage.params().tensors,
            Some(&opt),
            &info,
            Storage::F32,
        )?;
        last_good = Some(last_path.clone());
        write_curves(&history, &cfg.out_dir, &model)?;
        if let Some(h) = halted {
            stop = h;
            break;
        }
        if plateau {
            stop = StopReason::Plateau;
            break;
        }
    }
    bar.finish_and_clear();
    write_curves(&history, &cfg.out_dir, &model)?;
    Ok(TrainSummary {
        model,
        steps: pos.step,
        new_steps: pos.step - start_step,
        epochs_done: pos.epoch,
        elapsed: started.elapsed(),
        stop,
        final_train: history.train.last().map(|r| r.total),
        final_val,
        best,
        best_path,
        last_path,
        csv_path: cfg.out_dir.join(LOSS_CSV),
        png_path: cfg.out_dir.join(LOSS_PNG),
        history,
    })
}

/// The number `best.safetensors` is picked by: the term `select_by` of a
/// validation report when it has one, else its total.
fn selection_criterion(v: &StepReport, select_by: Option<&str>) -> f32 {
    select_by
        .and_then(|name| v.terms.iter().find(|(k, _)| k == name))
        .map_or(v.total, |(_, x)| *x)
}

/// Validations after the best one (all of them when there is no best).
/// Read from the history, so a resumed run counts those before the resume.
fn validations_since_best(history: &LossHistory, best: Option<(u64, f32)>) -> u64 {
    let best_step = best.map(|(s, _)| s);
    history
        .val
        .iter()
        .filter(|v| best_step.is_none_or(|b| v.step > b))
        .count() as u64
}

/// Mean loss terms over the clips of `clips` in evaluation mode.
pub fn validate(
    stage: &mut dyn Stage,
    data: &Dataset,
    clips: &[u32],
    batch_size: usize,
) -> anyhow::Result<StepReport> {
    let mut total = 0.0f64;
    let mut terms: Vec<(String, f64)> = Vec::new();
    let mut n = 0usize;
    for batch in data.batches(clips, batch_size, None, false) {
        let r = stage
            .eval_loss(&batch)
            .with_context(|| format!("{} validation", stage.name()))?;
        let w = batch.len() as f64;
        total += r.total as f64 * w;
        for (name, v) in &r.terms {
            match terms.iter_mut().find(|(k, _)| k == name) {
                Some((_, s)) => *s += *v as f64 * w,
                None => terms.push((name.clone(), *v as f64 * w)),
            }
        }
        n += batch.len();
    }
    let n = n.max(1) as f64;
    Ok(StepReport {
        total: (total / n) as f32,
        terms: terms
            .into_iter()
            .map(|(k, s)| (k, (s / n) as f32))
            .collect(),
        codebook: Vec::new(),
    })
}

fn checkpoint_info(
    cfg: &TrainConfig,
    model: &str,
    hash: &str,
    data: &Dataset,
    pos: &Position,
    mode: &Mode,
    best: Option<(u64, f32)>,
) -> CheckpointInfo {
    let mut extra = cfg.info.clone();
    extra.insert("model".into(), model.into());
    extra.insert("epoch".into(), pos.epoch.to_string());
    extra.insert("batch_in_epoch".into(), pos.batch_in_epoch.to_string());
    extra.insert("batch_size".into(), cfg.batch_size.to_string());
    extra.insert("seed".into(), cfg.seed.to_string());
    extra.insert("dataset".into(), data.dir.display().to_string());
    extra.insert("dataset_hash".into(), hash.into());
    if let Some((s, v)) = best {
        extra.insert("best_step".into(), s.to_string());
        extra.insert("best_loss".into(), v.to_string());
    }
    CheckpointInfo {
        step: pos.step,
        rng: mode.rng.state,
        extra,
    }
}

/// Removes the temporary files of atomic writes (`.NAME.tmp-PID`) that a
/// killed run left beside its outputs; holding the folder's lock, no live
/// run can own them.
fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let ours = [LAST, BEST, LossHistory::FILE, LOSS_CSV, LOSS_PNG];
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let stale = ours.iter().any(|f| name.starts_with(&format!(".{f}.tmp-")));
        if stale && e.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// On resume: `last` says the best state is step `best_step`, so
/// `best.safetensors` must hold a valid checkpoint of `model` at that step,
/// or at a later one than `last` (a kill after the best write and before
/// the last write; the resumed run writes that state again).
fn check_best(best_path: &Path, best_step: u64, last_step: u64, model: &str) -> anyhow::Result<()> {
    if !best_path.exists() {
        bail!(
            "cannot resume: {} names best step {best_step} but {} is missing \
             (train into a new --out, or copy the best checkpoint back)",
            best_path.with_file_name(LAST).display(),
            best_path.display()
        );
    }
    let (_, info) = checkpoint::read(best_path)
        .with_context(|| format!("resuming: checking {}", best_path.display()))?;
    if let Some(m) = info.extra.get("model").filter(|m| *m != model) {
        bail!(
            "cannot resume: {} is a {m} checkpoint, not {model}",
            best_path.display()
        );
    }
    if info.step != best_step && info.step <= last_step {
        bail!(
            "cannot resume: {} names best step {best_step} but {} holds step {}",
            best_path.with_file_name(LAST).display(),
            best_path.display(),
            info.step
        );
    }
    Ok(())
}

fn running_median(v: &[f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    Some(s[s.len() / 2])
}

fn progress_bar(show: bool, model: &str, len: u64, pos: u64) -> ProgressBar {
    let bar = if show {
        ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr())
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>10} [{bar:24}] {pos}/{len} {per_sec:>10} eta {eta:>4} {msg}",
        )
        .expect("a valid progress template")
        .progress_chars("=> "),
    );
    bar.set_prefix(model.to_string());
    bar.set_position(pos);
    bar
}

/// "ep 2 loss 0.412 pose 0.20 contact 0.31 | cb 64%/41 58%/37".
fn step_message(r: &StepReport, epoch: u64) -> String {
    let mut s = format!("ep {epoch} loss {:.4}", r.total);
    for (name, v) in &r.terms {
        s.push_str(&format!(" {name} {v:.3}"));
    }
    if !r.codebook.is_empty() {
        s.push_str(" | cb use/ppl");
        for c in &r.codebook {
            s.push_str(&format!(" {:.0}%/{:.0}", 100.0 * c.usage, c.perplexity));
        }
    }
    s
}

/// `loss.csv` and `loss.png` (train total, smoothed, and val total).
pub fn write_curves(history: &LossHistory, dir: &Path, model: &str) -> anyhow::Result<()> {
    history.write_csv(&dir.join(LOSS_CSV))?;
    if history.train.is_empty() {
        return Ok(());
    }
    let raw: Vec<(f64, f64)> = history
        .train
        .iter()
        .map(|r| (r.step as f64, r.total as f64))
        .collect();
    let window = (raw.len() / 20).clamp(1, 50);
    let series = vec![
        plot::Series {
            name: format!("{model} train (per step)"),
            color: [170, 200, 235],
            points: raw.clone(),
        },
        plot::Series {
            name: format!("{model} train (moving mean of {window})"),
            color: [30, 90, 200],
            points: plot::smoothed(&raw, window),
        },
        plot::Series {
            name: format!("{model} val"),
            color: [220, 40, 30],
            points: history
                .val
                .iter()
                .map(|v| (v.step as f64, v.total as f64))
                .collect(),
        },
    ];
    plot::write_line_chart(&dir.join(LOSS_PNG), &series)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_checkpoint_is_picked_by_the_named_term_or_the_total() {
        let v = StepReport {
            total: 0.8,
            terms: vec![("pose".into(), 0.3), ("keypoints".into(), 0.02)],
            codebook: Vec::new(),
        };
        assert_eq!(selection_criterion(&v, Some("keypoints")), 0.02);
        assert_eq!(selection_criterion(&v, None), 0.8);
        // A stage without the term (the Indexer) falls back to its total.
        assert_eq!(selection_criterion(&v, Some("index_ce")), 0.8);
    }
}
