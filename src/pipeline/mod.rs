//! The pipeline steps the CLI, the demo and the benchmark share: train one
//! stage through the model registry, evaluate methods into `metrics.json`,
//! write prediction outputs (`predict`), the demo (`demo`) and the full
//! Table-1 grid (`benchmark`).
//!
//! Layout of a run folder: `<out>/<model>/{best,last}.safetensors, loss.*`
//! per stage, `<out>/metrics.json`, `<out>/table.md`, `<out>/renders/`.

pub mod benchmark;
pub mod demo;
pub mod predict;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;

use crate::choice::Choice;
use crate::data::{Dataset, SplitKind};
use crate::eval::{self, HandSkinner, MetricsFile};
use crate::model::normalizer::NormOptions;
use crate::model::registry::{build_predictor, build_stage_with, Checkpoints, Method, ModelKind};
use crate::model::{Preset, Setting, Variant};
use crate::optim::{AdamWConfig, LrSchedule};
use crate::runtime::Context;
use crate::train::{self, TrainConfig, TrainSummary};

/// How long one stage trains.
#[derive(Clone, Debug, PartialEq)]
pub struct StagePlan {
    pub epochs: u64,
    pub max_steps: Option<u64>,
    /// Wall-clock budget of the stage's training (validated and
    /// checkpointed when spent).
    pub time_budget: Option<Duration>,
    /// Early stopping: validations in a row without a new best before the
    /// stage ends (validation runs once per epoch). None: no early stop.
    pub patience: Option<u64>,
}

/// Everything `train_stage` needs besides the model kind.
#[derive(Clone, Debug)]
pub struct StageRun<'a> {
    pub preset: &'a Preset,
    pub data: &'a Dataset,
    pub split: SplitKind,
    pub deps: &'a Checkpoints,
    pub plan: StagePlan,
    pub seed: u64,
    /// The stage's folder (checkpoints, curves).
    pub out_dir: PathBuf,
    pub resume: bool,
    pub batch_size: Option<usize>,
    pub lr: Option<f64>,
    /// AdamW's decoupled weight decay (default: the stage's, `stage_adamw`).
    pub weight_decay: Option<f64>,
    pub progress: bool,
    /// "name=value" loss-weight overrides (`LossWeights::set`).
    pub loss_weights: Vec<String>,
    /// Which sides the model standardises (`model::normalizer`).
    pub normalize: NormOptions,
    /// The val term that picks `best.safetensors` (`TrainConfig::select_by`);
    /// None: `SELECT_BY`.
    pub select_by: Option<String>,
    /// The learning-rate schedule (the demo and `benchmark`: constant).
    pub schedule: LrSchedule,
}

/// The default val term that picks the best checkpoint: the keypoint L1,
/// the loss term in MPJPE's terms. The val total is mostly the betas and
/// camera terms, which no input predicts, and it stopped falling at about
/// step 600 on the demo world while the val PA-MPJPE kept falling (issue
/// 10). Stages without the term (the Indexer) are picked by their total.
pub const SELECT_BY: &str = "keypoints";

/// The stage's best checkpoint under a run folder.
pub fn stage_dir(run: &Path, kind: ModelKind) -> PathBuf {
    run.join(kind.name())
}

/// The best checkpoints that exist under a run folder.
pub fn checkpoints_in(run: &Path) -> Checkpoints {
    let best = |k: ModelKind| {
        let p = stage_dir(run, k).join(train::BEST);
        p.is_file().then_some(p)
    };
    Checkpoints {
        intercode: best(ModelKind::InterCode),
        indexer: best(ModelKind::Indexer),
        interpred: best(ModelKind::InterPred),
        hctformer: best(ModelKind::HctFormer),
        hctdiff: best(ModelKind::HctDiff),
        latentact_diff: best(ModelKind::LatentActDiff),
    }
}

/// Builds `kind` through the registry and trains it on the split's train
/// part, validating on its val part.
pub fn train_stage(
    ctx: &Arc<Context>,
    kind: ModelKind,
    run: &StageRun,
) -> anyhow::Result<TrainSummary> {
    let split = run.data.split(run.split)?;
    if split.train.is_empty() {
        anyhow::bail!(
            "split {} of {} has an empty train part ({} val, {} test clips): nothing to train on",
            run.split.name(),
            run.data.dir.display(),
            split.val.len(),
            split.test.len()
        );
    }
    let mut stage = build_stage_with(
        ctx,
        kind,
        run.preset,
        run.data,
        &split.train,
        run.deps,
        run.seed,
        run.normalize,
    )?;
    if !run.loss_weights.is_empty() {
        let name = stage.name();
        let weights = stage.loss_weights_mut().ok_or_else(|| {
            anyhow::anyhow!("{name} has no trajectory loss weights to set (--loss-weight)")
        })?;
        for w in &run.loss_weights {
            weights.set(w)?;
        }
        eprintln!("{name} loss weights: {weights:?}");
    }
    let mut cfg = TrainConfig::new(&run.out_dir);
    if let Some(w) = stage.loss_weights_mut() {
        cfg.info.insert("loss_weights".into(), format!("{w:?}"));
    }
    cfg.epochs = run.plan.epochs;
    cfg.max_steps = run.plan.max_steps;
    cfg.time_budget = run.plan.time_budget;
    cfg.patience = run.plan.patience;
    cfg.batch_size = run.batch_size.unwrap_or(run.preset.batch_size);
    cfg.adamw = stage_adamw(kind, run.preset, run.lr);
    if let Some(w) = run.weight_decay {
        cfg.adamw.weight_decay = w;
    }
    cfg.schedule = run.schedule.clone();
    cfg.info
        .insert("lr_schedule".into(), format!("{:?}", run.schedule));
    cfg.select_by = match run.select_by.as_deref().unwrap_or(SELECT_BY) {
        "total" => None,
        term => Some(term.to_string()),
    };
    cfg.info.insert(
        "select_by".into(),
        cfg.select_by.clone().unwrap_or_else(|| "total".into()),
    );
    cfg.seed = run.seed;
    cfg.resume = run.resume;
    cfg.progress = run.progress;
    cfg.info.insert("preset".into(), run.preset.name.clone());
    cfg.info.insert(
        "query_init".into(),
        format!("{:?}", run.preset.query_init).to_lowercase(),
    );
    if kind == ModelKind::InterCode {
        cfg.info
            .insert("gumbel_tau".into(), run.preset.gumbel_tau.to_string());
        cfg.info.insert(
            "dead_code_reset".into(),
            run.preset.dead_code_reset.name().into(),
        );
        cfg.info.insert(
            "intercode_images".into(),
            run.preset.intercode_images.name().into(),
        );
    }
    cfg.info.insert(
        "contact_unknown".into(),
        run.preset.contact_unknown.name().into(),
    );
    cfg.info.insert(
        "contact_volume".into(),
        run.preset.contact_volume.name().into(),
    );
    if kind != ModelKind::InterCode {
        cfg.info
            .insert("trained_for".into(), run.preset.trained_for.name().into());
        cfg.info
            .insert("goal_input".into(), run.preset.goal_input.name().into());
    }
    cfg.info
        .insert("normalize".into(), run.normalize.name().into());
    cfg.info
        .insert("text_prior".into(), run.normalize.text_prior.name().into());
    cfg.info.insert("split".into(), run.split.name().into());
    for (name, p) in [
        ("intercode", &run.deps.intercode),
        ("indexer", &run.deps.indexer),
        ("interpred", &run.deps.interpred),
        ("hctformer", &run.deps.hctformer),
        ("hctdiff", &run.deps.hctdiff),
        ("latentact-diff", &run.deps.latentact_diff),
    ] {
        if let Some(p) = p {
            cfg.info
                .insert(format!("dep.{name}"), p.display().to_string());
        }
    }
    train::train(stage.as_mut(), run.data, &split.train, &split.val, &cfg)
}

/// The rows of every report: the paper's four methods (LatentAct with the
/// official argmax codes and, ours, with the expected latent; HCTFormer;
/// HCTDiff and LatentAct-Diff), the two lookup floors (the per-action and
/// the global train mean) and nearest-neighbour retrieval, so a table shows
/// what beating the data's plain structure takes.
pub const REPORTED_METHODS: [Method; 8] = [
    Method::LatentAct,
    Method::LatentActExpected,
    Method::HctFormer,
    Method::HctDiff,
    Method::LatentActDiff,
    Method::ActionMean,
    Method::TrainMean,
    Method::Nearest,
];

/// `REPORTED_METHODS` less the diffusion rows whose checkpoint `ckpts`
/// lacks, for a run that trained the regressors' four stages only.
pub fn reported_methods(ckpts: &Checkpoints) -> Vec<Method> {
    REPORTED_METHODS
        .into_iter()
        .filter(|m| match m {
            Method::HctDiff => ckpts.hctdiff.is_some(),
            Method::LatentActDiff => ckpts.latentact_diff.is_some(),
            _ => true,
        })
        .collect()
}

/// The Indexer's per-quantizer accuracy and CE on `part` against the code
/// frequencies of the train part (`model::indexer_stats`), forecast with the
/// hand visible: `out/indexer.md` and `out/indexer.json`. Returns the table.
pub fn write_indexer_stats(
    ctx: &Arc<Context>,
    preset: &Preset,
    data: &Dataset,
    split: SplitKind,
    part: &str,
    ckpts: &Checkpoints,
    out: &Path,
) -> anyhow::Result<String> {
    use crate::model::indexer_stats::{quantizer_stats, stats_table};
    use crate::model::registry::{load_indexer, load_intercode};
    let need = |p: &Option<PathBuf>, what: &str| {
        p.clone()
            .ok_or_else(|| anyhow::anyhow!("the Indexer's statistics need the {what} checkpoint"))
    };
    let dims = data.dims();
    let mut intercode = load_intercode(ctx, preset, dims, &need(&ckpts.intercode, "intercode")?)?;
    let indexer = load_indexer(ctx, preset, dims, &need(&ckpts.indexer, "indexer")?)?;
    let cond = crate::model::Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    let stats = quantizer_stats(
        &mut intercode,
        &indexer,
        data,
        &data.split(split)?.train,
        &eval_clips(data, split, part)?,
        preset.batch_size,
        cond,
    )?;
    let table = format!(
        "Indexer codes on the {part} part (forecast, hand visible), against the code \
         frequencies of the train part:\n\n{}",
        stats_table(&stats, preset.codebook_size)
    );
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::tensor_io::write_atomic(&out.join("indexer.md"), table.as_bytes())?;
    crate::tensor_io::write_atomic(
        &out.join("indexer.json"),
        serde_json::to_string_pretty(&stats)?.as_bytes(),
    )?;
    Ok(table)
}

/// Which clips of a split to evaluate.
pub fn eval_clips(data: &Dataset, split: SplitKind, part: &str) -> anyhow::Result<Vec<u32>> {
    let s = data.split(split)?;
    match part {
        "test" => Ok(s.test.clone()),
        "val" => Ok(s.val.clone()),
        "train" => Ok(s.train.clone()),
        other => anyhow::bail!("unknown split part {other:?}: expected test, val or train"),
    }
}

/// One evaluation's inputs: the models of `ckpts`, scored on a part of a
/// split under `conditions`. `run` and `run_sampled` score a list of methods.
pub struct Evaluation<'a> {
    pub ctx: &'a Arc<Context>,
    pub preset: &'a Preset,
    pub data: &'a Dataset,
    pub split: SplitKind,
    /// `val`, `test` or `train`.
    pub part: &'a str,
    pub ckpts: &'a Checkpoints,
    pub conditions: &'a [(Setting, Variant)],
    pub skinner: &'a HandSkinner,
}

impl Evaluation<'_> {
    /// Scores `methods` with one deterministic prediction per clip, writing
    /// `out/metrics.json` and `out/table.md`.
    pub fn run(&self, methods: &[Method], out: &Path) -> anyhow::Result<MetricsFile> {
        self.run_sampled(methods, false, 1, out)
    }

    /// `run` with `samples` predictions per clip (`eval --samples`): for
    /// N > 1 every row also gets its multi-sample figures, drawn for the
    /// methods that sample (`Method::samples`); N = 1 is `run` exactly.
    /// `stochastic` keeps the Gumbel draw in the LatentAct rows.
    pub fn run_sampled(
        &self,
        methods: &[Method],
        stochastic: bool,
        samples: usize,
        out: &Path,
    ) -> anyhow::Result<MetricsFile> {
        let Evaluation {
            ctx,
            preset,
            data,
            split,
            part,
            ckpts,
            conditions,
            skinner,
        } = *self;
        if samples == 0 || samples > eval::MAX_SAMPLES {
            anyhow::bail!(
                "{samples} samples per clip: give 1 to {}",
                eval::MAX_SAMPLES
            );
        }
        let clips = eval_clips(data, split, part)?;
        let mut results = Vec::new();
        let train = &data.split(split)?.train;
        // One tick per method and setting: a diffusion method's sampling can
        // take minutes per setting, with nothing else on the screen.
        let bar = crate::progress::bar(
            (methods.len() * conditions.len()) as u64,
            &format!("eval {part}"),
            "method × setting",
        );
        for &m in methods {
            let mut p: Box<dyn crate::model::Predict> = match m.lookup_key() {
                Some(key) => crate::model::lookup::fit(data, train, key)?,
                None => build_predictor(ctx, m, preset, data, ckpts)
                    .with_context(|| format!("building {}", m.name()))?,
            };
            bar.set_message(m.name());
            for &condition in conditions {
                results.extend(eval::evaluate_method_samples(
                    m.name(),
                    p.as_mut(),
                    data,
                    &clips,
                    &[condition],
                    stochastic,
                    Some((samples, m.samples())),
                    skinner,
                    preset.batch_size,
                )?);
                bar.inc(1);
            }
        }
        bar.finish_and_clear();
        let file = MetricsFile {
            preset: preset.name.clone(),
            split: split.name().into(),
            part: part.into(),
            results,
        };
        file.write(&out.join(MetricsFile::FILE))?;
        crate::tensor_io::write_atomic(&out.join("table.md"), file.table().as_bytes())?;
        Ok(file)
    }
}

/// Parses a comma-separated list with `parse`.
/// A comma-separated list; an empty one (`""`, `","`) is an error.
pub fn parse_list<T>(s: &str, parse: impl Fn(&str) -> anyhow::Result<T>) -> anyhow::Result<Vec<T>> {
    let items: Vec<T> = s
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(parse)
        .collect::<anyhow::Result<_>>()?;
    if items.is_empty() {
        anyhow::bail!("the list {s:?} is empty: give at least one value");
    }
    Ok(items)
}

pub fn parse_method(s: &str) -> anyhow::Result<Method> {
    match s.to_ascii_lowercase().as_str() {
        "latentact" => Ok(Method::LatentAct),
        "latentact-expected" => Ok(Method::LatentActExpected),
        "interpred-true-codes" => Ok(Method::InterPredTrueCodes),
        "hctformer" => Ok(Method::HctFormer),
        "hctdiff" => Ok(Method::HctDiff),
        "latentact-diff" => Ok(Method::LatentActDiff),
        "action-mean" => Ok(Method::ActionMean),
        "train-mean" => Ok(Method::TrainMean),
        "intercode-recon" => Ok(Method::Reconstruction),
        "nn-retrieval" => Ok(Method::Nearest),
        "text-ridge" => Ok(Method::TextRidge),
        other => anyhow::bail!(
            "unknown method {other:?}: expected latentact, latentact-expected, hctformer, hctdiff, latentact-diff, action-mean, \
             train-mean, \
             intercode-recon, interpred-true-codes, nn-retrieval or text-ridge"
        ),
    }
}

pub fn parse_split(s: &str) -> anyhow::Result<SplitKind> {
    SplitKind::parse(s).ok_or_else(|| {
        anyhow::anyhow!("unknown split {s:?}: expected task, object, action or scene")
    })
}

/// The optimiser of a stage, as the official code sets it: the VQ stages
/// (InterCode, InterPred) and the FeedForward baseline take the preset's
/// betas and weight decay (`options/vq_option.py`: β2 0.99, no decay); the
/// Indexer is built with torch's AdamW defaults (`train_prior.py`: β2
/// 0.999, weight decay 0.01). `lr` overrides the preset's rate.
pub fn stage_adamw(kind: ModelKind, preset: &Preset, lr: Option<f64>) -> AdamWConfig {
    let (beta2, weight_decay) = match kind {
        ModelKind::Indexer => (0.999, 0.01),
        _ => (preset.beta2, preset.weight_decay),
    };
    AdamWConfig {
        lr: lr.unwrap_or(preset.lr),
        beta1: preset.beta1,
        beta2,
        weight_decay,
        ..AdamWConfig::default()
    }
}

/// The report line of a finished (or skipped) stage.
pub fn stage_line(s: &TrainSummary, run: &Path) -> eval::report::StageLine {
    let rel = s
        .png_path
        .strip_prefix(run)
        .map(|p| p.display().to_string())
        .ok();
    eval::report::StageLine {
        model: s.model.clone(),
        steps: s.steps,
        epochs: s.epochs_done,
        seconds: s.elapsed.as_secs_f64(),
        stop: match s.stop {
            train::StopReason::Epochs => "epochs".into(),
            train::StopReason::StepLimit => "step limit".into(),
            train::StopReason::TimeBudget => "time budget".into(),
            train::StopReason::Plateau => "plateau".into(),
        },
        final_train: s.final_train,
        best: s.best.map(|b| b.1),
        loss_png: rel.filter(|_| s.png_path.is_file()),
    }
}

/// Fails before any training where InterCode is to read each frame's image
/// features (`InterCodeImages::PerFrame`) but `data` has none.
pub fn check_intercode_images(
    preset: &crate::model::Preset,
    data: &crate::data::Dataset,
) -> anyhow::Result<()> {
    if preset.intercode_images == crate::model::inputs::InterCodeImages::PerFrame
        && !data.clips.has_frame_features()
    {
        anyhow::bail!(
            "{}: InterCode is to read each frame's image features (--intercode-images \
             per-frame, the official decoder), but this dataset has no frame_features: \
             synthesise it with `latentact data synth --frame-features`, or pass \
             --intercode-images first",
            data.dir.display()
        );
    }
    Ok(())
}

/// Warns where the goal image is summed into the first image's input
/// (`GoalInput::Sum`) of models shared by all settings (`shared`: the flag
/// that makes them so): their one input then holds the first image alone or
/// first + goal, with nothing to tell them apart.
pub fn warn_goal_sum_in_shared_models(preset: &crate::model::Preset, shared: &str) {
    if preset.goal_input == crate::model::inputs::GoalInput::Sum {
        eprintln!(
            "warning: --goal-input sum with {shared}: one model then sees the first image alone \
             (forecast) and first + goal (interp) in the same input, with nothing to tell them \
             apart; the official code sums only in models trained for one setting (on val this \
             cost LatentAct about 1 cm, docs/model-diagnosis.md item 36)"
        );
    }
}
