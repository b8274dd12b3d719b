//! `latentact train MODEL`: train one stage on a split's train part.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::choice::Choice;
use crate::data::Dataset;
use crate::model::normalizer::NormOptions;
use crate::model::registry::{Checkpoints, ModelKind};
use crate::model::Preset;
use crate::pipeline::{parse_split, train_stage, StagePlan, StageRun};
use crate::runtime::Context;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The model to train: intercode (first), then indexer and interpred (both need
    /// --intercode; interpred also --indexer), or the baselines on their own: hctformer
    /// (a transformer decoder), hctdiff (MDM-style diffusion with HCTFormer's conditioning) and latentact-diff (the same diffusion in InterCode's latent space; needs --intercode).
    #[arg(value_parser = ["intercode", "indexer", "interpred", "hctformer", "hctdiff", "latentact-diff"])]
    model: String,
    /// Dataset directory (manifest.json + shards).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Model preset: paper, small (the default on CPU/lavapipe) or tiny (tests).
    #[arg(long, default_value = "small")]
    preset: String,
    /// Generalisation split whose train part is trained on (val part validates):
    /// task, object, action or scene.
    #[arg(long, default_value = "task")]
    split: String,
    /// Output folder: best.safetensors, last.safetensors, history.json, loss.csv, loss.png.
    /// A fresh run overwrites the checkpoints there; use --resume to continue them. One run
    /// at a time: the folder is locked while a run lasts (OUT/.latentact.lock holds its pid).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Passes over the train part, 1..=1000000.
    #[arg(long, default_value_t = 10, value_parser = super::limits::epochs)]
    epochs: u64,
    /// Stop after this many optimisation steps in all, 1..=1e9 (default: no limit).
    #[arg(long, value_parser = super::limits::steps)]
    steps: Option<u64>,
    /// Stop when this many seconds of training have passed (validating and saving then);
    /// a finite number in (0, 1e7].
    #[arg(long, value_name = "SECONDS", value_parser = super::limits::seconds)]
    time_budget: Option<f64>,
    /// Early stopping: end once this many validations in a row (one per epoch) have not
    /// improved on the best validation loss, 1..=1000000 (default: no early stop).
    #[arg(long, value_parser = super::limits::epochs)]
    patience: Option<u64>,
    /// Batch size, 1..=4096 (default: the preset's).
    #[arg(long, value_parser = super::limits::batch_size)]
    batch_size: Option<usize>,
    /// AdamW learning rate, a finite number in (0, 10] (default: the preset's: 1e-3 for small,
    /// 3e-4 for paper and tiny).
    #[arg(long, value_parser = super::limits::learning_rate)]
    lr: Option<f64>,
    /// AdamW's decoupled weight decay, a finite number in [0, 10] (default: the official
    /// code's: 0 for InterCode, InterPred and HCTFormer, and HCTDiff (MDM's), 0.01 for the
    /// Indexer).
    #[arg(long, value_parser = super::limits::weight_decay)]
    weight_decay: Option<f64>,
    /// The validation loss term that picks best.safetensors: `keypoints` (the default: the
    /// keypoint L1, in MPJPE's terms; a stage without it, the Indexer, falls back to its
    /// total), `total`, or another term of the stage's loss.csv.
    #[arg(long, default_value = "keypoints")]
    select_by: String,
    /// Multiply the learning rate by --lr-gamma every this many steps (PyTorch's StepLR; the
    /// official code decays at fixed milestones). Default: a constant rate.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    lr_step: Option<u64>,
    /// The factor of each --lr-step decay, in (0, 1].
    #[arg(long, default_value_t = 0.1, value_parser = super::limits::lr_gamma)]
    lr_gamma: f64,
    /// Seed of the initialisation, batch order and dropout/Gumbel noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from OUT/last.safetensors (parameters, optimiser, step, RNG, history),
    /// exactly where it stopped; starts fresh when there is none.
    #[arg(long)]
    resume: bool,
    /// Trained InterCode checkpoint (needed by indexer and interpred: the Indexer's target
    /// codes and InterPred's training codes are its encoder's, and InterPred decodes with its
    /// codebook).
    #[arg(long, value_name = "CKPT")]
    intercode: Option<PathBuf>,
    /// Trained Indexer checkpoint (no stage needs it to train; kept in the checkpoint's
    /// provenance when given).
    #[arg(long, value_name = "CKPT")]
    indexer: Option<PathBuf>,
    /// Set a loss weight, e.g. `--loss-weight centroid=0.1` (repeatable). Names: pose (1),
    /// pose_split (0.5), contact (0.1), contact_pos_weight (5), contact_unknown_frames (1: the
    /// weight of frames without a known contact in the contact BCE, ours; 0 is the official
    /// mask), commit (0.02, InterCode),
    /// translation (0), rotation (0), centroid (0), keypoints (10: L1 on the 21 skinned
    /// keypoints, ours; 0 is the official loss), aligned_keypoints (0: L1 on the keypoints
    /// after PA-MPJPE's per-clip similarity, ours), velocity (0, ours), smooth_l1_beta (1); the
    /// others are the official code's. Not for the indexer (a cross-entropy).
    #[arg(long = "loss-weight", value_name = "NAME=VALUE")]
    loss_weights: Vec<String>,
    /// Standardise per dimension (mean and std of the train clips, stored in the checkpoint):
    /// `all` (inputs and targets, the default), `inputs` (text and image features), `targets`
    /// (the 70-dim trajectory, its global orientations unwrapped to one axis-angle vector per
    /// rotation; the loss is taken in standardised units) or `none` (the official code).
    /// Without it the unit-norm text features and the metre-scale translations hardly register
    /// next to the image features and the axis-angle pose.
    #[arg(long, default_value = "all", value_parser = ["all", "inputs", "targets", "none"])]
    normalize: String,
    /// How the per-frame query tables (InterCode's decoder, InterPred, HCTFormer) start:
    /// `sinusoidal` (ours: neighbouring frames start alike, so the predicted motion is smooth
    /// in time from the first steps) or `random` (torch.randn, the official code).
    #[arg(long, default_value = "sinusoidal", value_parser = ["sinusoidal", "random"])]
    query_init: String,
    /// Add a fixed frame encoding to the per-frame memory of InterCode's decoder and InterPred:
    /// `on` (ours: the official memory tells the frames apart by each frame's own video
    /// feature, which our data lacks) or `off` (the official architecture).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    memory_positions: String,
    /// Add a linear readout of the clip's mean quantized code to every frame of InterCode's
    /// decoder output, started at zero. `off` (the default, the official decoder) or `on` (ours:
    /// the reconstruction then reads the per-clip finger pose and betas from its codes, which
    /// the official decoder does not learn to do, but the codes that carry them are harder for
    /// the Indexer to predict, and LatentAct did worse; docs/model-diagnosis.md, item 23).
    #[arg(long, default_value = "off", value_parser = ["on", "off"])]
    code_readout: String,
    /// Start every trajectory at a prior that is linear in the text features, fitted in closed
    /// form on the train clips (λ by cross-validation over the train tasks) and added, frozen,
    /// to the output of InterCode's decoder, InterPred and HCTFormer, so the network learns the
    /// residual (HCTDiff denoises the residual and adds the prior to its samples). `action` (ours: a ridge regression of the train mean trajectory of the clip's
    /// action on the text, so each prediction starts at its action's mean motion), `ridge` (a
    /// ridge regression of the clip's own trajectory on the text) or `off` (the official
    /// models).
    #[arg(long, default_value = "action", value_parser = ["action", "ridge", "off"])]
    text_prior: String,
    /// Temperature of InterCode's Gumbel code choice in training: `official` (0.5, the
    /// official `--sample_codebook_temp`, set at D = 512), `scaled` (0.5 · D / 512, the same
    /// ratio of noise to squared code distance at this preset's width: 0.125 at the small
    /// preset) or a number in [0, 10] (0: argmin). Stored in the checkpoint.
    #[arg(long, default_value = "official")]
    gumbel_tau: String,
    /// Which batch rows InterCode's dead codes are reset to: `random` (ours: rows drawn by
    /// the device RNG, so resets spread over the batch's clips) or `official` (the official
    /// `_tile(x)[:K]`: code k takes row k, the frames of the batch's first clips). Stored in
    /// the checkpoint info; `benchmark` takes the official one.
    #[arg(long, default_value = "random", value_parser = crate::ops::vq_ema::DeadCodeReset::parse)]
    dead_code_reset: crate::ops::vq_ema::DeadCodeReset,
    /// What the contact module takes for a clip (or frame) without a contact point:
    /// `features` (ours: a learned 32-vector replaces the module's output) or `volume` (the
    /// official learned 16³ volume replaces its input heatmap). A checkpoint's parameters say
    /// which it has, so `eval` and `predict` need no flag; `benchmark` takes `volume`.
    #[arg(long, default_value = "features", value_parser = crate::model::contact_module::ContactUnknown::parse)]
    contact_unknown: crate::model::contact_module::ContactUnknown,
    /// The conditioning the model trains on (and validates on): `all` (ours: one model for
    /// the four settings, each sample drawing forecast or interp and hand or hand removed) or
    /// one setting, `forecast-hand`, `forecast-nohand`, `interp-hand` or `interp-nohand` (the
    /// official code trains an Indexer, an InterPred and a baseline per setting). InterCode
    /// trains without a setting either way. Stored in the checkpoint info.
    #[arg(long, default_value = "all", value_parser = crate::model::inputs::TrainedFor::parse)]
    setting: crate::model::inputs::TrainedFor,
    /// The contact module's heatmap: `centroid` (ours: one Gaussian at the frame's contact
    /// point) or `vertices` (the official volume: the sum of a Gaussian at every contact vertex
    /// of the frame's true hand). Stored in the checkpoint info, so `eval` and `predict` need
    /// no flag; `benchmark` takes `vertices`.
    #[arg(long, default_value = "centroid", value_parser = crate::model::contact_module::ContactVolume::parse)]
    contact_volume: crate::model::contact_module::ContactVolume,
    /// The image features InterCode's decoder reads while InterCode trains: `first` (ours: the
    /// first frame's, what every later stage has) or `per-frame` (the official decoder: each
    /// frame's own, from a dataset made with `data synth --frame-features`). Only InterCode
    /// reads it; stored in its checkpoint info. `benchmark` takes `per-frame`.
    #[arg(long, default_value = "first", value_parser = crate::model::inputs::InterCodeImages::parse)]
    intercode_images: crate::model::inputs::InterCodeImages,
    /// Where the Indexer, InterPred and LatentAct-Diff take the interpolation setting's goal
    /// image: `slot` (ours: an input of its own, a learned vector when forecasting) or `sum`
    /// (the official data loader: the first and goal features summed into the one image
    /// input). Stored in the checkpoint info; `benchmark` takes `sum`.
    #[arg(long, default_value = "slot", value_parser = crate::model::inputs::GoalInput::parse)]
    goal_input: crate::model::inputs::GoalInput,
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let kind = ModelKind::parse(&args.model)?;
    if kind == ModelKind::InterCode && args.setting != crate::model::inputs::TrainedFor::All {
        anyhow::bail!(
            "--setting {}: InterCode trains without a setting (its decoder sees every clip's \
             own inputs); the setting is for the stages after it",
            args.setting.name()
        );
    }
    let mut preset = Preset::by_name(&args.preset)?;
    let split = parse_split(&args.split)?;
    let data = Dataset::open(&args.data)?;
    preset.frames = data.frames();
    preset.query_init = crate::model::decoder::QueryInit::parse(&args.query_init)?;
    preset.memory_positions = args.memory_positions == "on";
    preset.code_readout = args.code_readout == "on";
    preset.gumbel_tau =
        crate::model::preset::GumbelTau::parse(&args.gumbel_tau)?.at(preset.d_model);
    preset.dead_code_reset = args.dead_code_reset;
    preset.contact_unknown = args.contact_unknown;
    preset.trained_for = args.setting;
    preset.contact_volume = args.contact_volume;
    preset.intercode_images = args.intercode_images;
    preset.goal_input = args.goal_input;
    if preset.trained_for == crate::model::inputs::TrainedFor::All && kind != ModelKind::InterCode {
        crate::pipeline::warn_goal_sum_in_shared_models(&preset, "--setting all");
    }
    if kind == ModelKind::InterCode {
        crate::pipeline::check_intercode_images(&preset, &data)?;
    }
    let deps = Checkpoints {
        intercode: args.intercode,
        indexer: args.indexer,
        ..Checkpoints::default()
    };
    let ctx = Context::new()?;
    let run = StageRun {
        preset: &preset,
        data: &data,
        split,
        deps: &deps,
        plan: StagePlan {
            epochs: args.epochs,
            max_steps: args.steps,
            time_budget: args.time_budget.map(Duration::from_secs_f64),
            patience: args.patience,
        },
        seed: args.seed,
        out_dir: args.out.clone(),
        resume: args.resume,
        batch_size: args.batch_size,
        lr: args.lr,
        progress: true,
        loss_weights: args.loss_weights.clone(),
        normalize: NormOptions {
            text_prior: crate::model::text_prior::PriorKind::parse(&args.text_prior)?,
            ..NormOptions::parse(&args.normalize)?
        },
        weight_decay: args.weight_decay,
        select_by: Some(args.select_by.clone()),
        schedule: match args.lr_step {
            None => crate::optim::LrSchedule::Constant,
            Some(every) => crate::optim::LrSchedule::Step {
                warmup: 0,
                every,
                gamma: args.lr_gamma,
            },
        },
    };
    let s = train_stage(&ctx, kind, &run)?;
    println!(
        "{}: {} steps ({} new) in {:.1} s, {} epochs, stopped by {:?}; last train loss {:?}, \
         best {:?}; checkpoints in {}",
        s.model,
        s.steps,
        s.new_steps,
        s.elapsed.as_secs_f64(),
        s.epochs_done,
        s.stop,
        s.final_train,
        s.best,
        args.out.display()
    );
    Ok(())
}
