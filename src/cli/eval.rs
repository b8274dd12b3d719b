//! `latentact eval`: Table-1 figures of trained methods on a split.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;

use crate::data::Dataset;
use crate::eval::{parse_setting, parse_variant, HandSkinner};
use crate::model::registry::{Checkpoints, Method, ModelKind};
use crate::model::Preset;
use crate::pipeline::{checkpoints_in, parse_list, parse_method, parse_split, Evaluation};
use crate::runtime::Context;

/// Checkpoint flags shared by eval and predict.
#[derive(Args, Debug, Clone)]
pub struct CheckpointArgs {
    /// A run folder with <model>/best.safetensors per stage (what demo, benchmark and
    /// `train --out RUN/<model>` write); the per-model flags below override it.
    #[arg(long, value_name = "DIR")]
    pub checkpoints: Option<PathBuf>,
    /// InterCode checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub intercode: Option<PathBuf>,
    /// Indexer checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub indexer: Option<PathBuf>,
    /// InterPred checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub interpred: Option<PathBuf>,
    /// HCTFormer checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub hctformer: Option<PathBuf>,
    /// HCTDiff checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub hctdiff: Option<PathBuf>,
    /// LatentAct-Diff checkpoint (overrides --checkpoints).
    #[arg(long, value_name = "CKPT")]
    pub latentact_diff: Option<PathBuf>,
}

impl CheckpointArgs {
    /// The checkpoint paths `methods` need; a --checkpoints folder that does
    /// not exist, or lacks a checkpoint a method needs that no per-model flag
    /// gives, is an error naming the folder and the file.
    pub fn resolve_for(&self, methods: &[Method]) -> anyhow::Result<Checkpoints> {
        let c = self.resolve()?;
        let Some(dir) = &self.checkpoints else {
            return Ok(c);
        };
        for &m in methods {
            let needs: &[(ModelKind, &Option<std::path::PathBuf>)] = match m {
                Method::LatentAct | Method::LatentActExpected | Method::InterPredTrueCodes => &[
                    (ModelKind::InterCode, &c.intercode),
                    (ModelKind::Indexer, &c.indexer),
                    (ModelKind::InterPred, &c.interpred),
                ],
                Method::HctFormer => &[(ModelKind::HctFormer, &c.hctformer)],
                Method::HctDiff => &[(ModelKind::HctDiff, &c.hctdiff)],
                Method::LatentActDiff => &[
                    (ModelKind::InterCode, &c.intercode),
                    (ModelKind::LatentActDiff, &c.latentact_diff),
                ],
                Method::Reconstruction => &[(ModelKind::InterCode, &c.intercode)],
                // Built from the split's train clips.
                Method::ActionMean | Method::TrainMean | Method::Nearest | Method::TextRidge => &[],
            };
            for (kind, path) in needs {
                if path.is_none() {
                    anyhow::bail!(
                        "{} needs the {} checkpoint, but --checkpoints {} has no {}/{} \
                         (train it there, or give --{} PATH)",
                        m.name(),
                        kind.name(),
                        dir.display(),
                        kind.name(),
                        crate::train::BEST,
                        kind.name()
                    );
                }
            }
        }
        Ok(c)
    }

    /// The checkpoint paths; a --checkpoints folder that does not exist is
    /// an error naming it.
    pub fn resolve(&self) -> anyhow::Result<Checkpoints> {
        if let Some(dir) = &self.checkpoints {
            if !dir.is_dir() {
                anyhow::bail!(
                    "--checkpoints {}: no such folder (give the run folder that holds \
                     <model>/best.safetensors)",
                    dir.display()
                );
            }
        }
        let base = self
            .checkpoints
            .as_deref()
            .map(checkpoints_in)
            .unwrap_or_default();
        Ok(Checkpoints {
            intercode: self.intercode.clone().or(base.intercode),
            indexer: self.indexer.clone().or(base.indexer),
            interpred: self.interpred.clone().or(base.interpred),
            hctformer: self.hctformer.clone().or(base.hctformer),
            hctdiff: self.hctdiff.clone().or(base.hctdiff),
            latentact_diff: self.latentact_diff.clone().or(base.latentact_diff),
        })
    }
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Dataset directory.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Split: task, object, action or scene.
    #[arg(long, default_value = "task")]
    split: String,
    /// Part of the split to score: test or val.
    #[arg(long, default_value = "test")]
    part: String,
    /// Preset the checkpoints were trained with.
    #[arg(long, default_value = "small")]
    preset: String,
    #[command(flatten)]
    ckpts: CheckpointArgs,
    /// Output folder: metrics.json and table.md.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Settings, comma-separated: forecast (first image), interp (also the goal image).
    #[arg(long, default_value = "forecast,interp")]
    settings: String,
    /// Image-feature variants, comma-separated: hand, nohand.
    #[arg(long, default_value = "hand,nohand")]
    variants: String,
    /// Methods, comma-separated: latentact (the Indexer's codes by argmax, as the official code), latentact-expected (the same checkpoints decoding the expected codebook latent under the Indexer's distribution), hctformer, hctdiff (one DDIM sample, --sampling-steps steps, with guidance 2.5, seeded: the same every run), latentact-diff (the same sampling in InterCode's latent space, decoded by the InterCode decoder), and the lookup floors action-mean (the train mean of the clip's action) train-mean (one mean for all clips), nn-retrieval (the train clip nearest by the conditioning features), text-ridge (a ridge regression of the trajectory on the text features, λ by cross-validation over the train tasks), intercode-recon (InterCode's reconstruction of the true trajectory: an oracle, the two-stage route's ceiling) and interpred-true-codes (InterPred fed the InterCode encoder's codes of the true trajectory: the same ceiling through InterPred's decoder).
    #[arg(long, default_value = "latentact,hctformer,action-mean")]
    methods: String,
    /// Gumbel-sample LatentAct's codes (temperature 0.5) instead of argmax.
    #[arg(long)]
    stochastic: bool,
    /// Predictions per clip. With N > 1 each row also gets best-of-N MPJPE
    /// (per clip the lowest of its N), the means over the N of MPJPE,
    /// PA-MPJPE and F1, and the samples' diversity (mean pairwise joint
    /// distance, cm), in metrics.json and a second table. LatentAct
    /// (Gumbel-sampled codes), HCTDiff and LatentAct-Diff (new DDIM noise)
    /// draw N samples;
    /// deterministic methods give one prediction N times (diversity 0).
    #[arg(long, default_value_t = 1, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..=crate::eval::MAX_SAMPLES as i64))]
    samples: u32,
    /// DDIM steps of HCTDiff's and LatentAct-Diff's sampling, 1..=1000 (50:
    /// the default; the demo samples with 10 to keep its time).
    #[arg(long, default_value_t = crate::model::preset::DEFAULT_SAMPLING_STEPS as u32, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..=crate::diffusion::STEPS as i64))]
    sampling_steps: u32,
    /// MANO asset for the keypoints (default: the bundled procedural hand).
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let mut preset = Preset::by_name(&args.preset)?;
    let split = parse_split(&args.split)?;
    let settings = parse_list(&args.settings, parse_setting).context("--settings")?;
    let variants = parse_list(&args.variants, parse_variant).context("--variants")?;
    let methods = parse_list(&args.methods, parse_method).context("--methods")?;
    let mut conditions = Vec::new();
    for &s in &settings {
        for &v in &variants {
            conditions.push((s, v));
        }
    }
    let data = Dataset::open(&args.data)?;
    preset.frames = data.frames();
    preset.sampling_steps = args.sampling_steps as usize;
    let ctx = Context::new()?;
    let asset = crate::mano::load_or_procedural(args.mano.as_deref())?;
    let skinner = HandSkinner::new(&ctx, &asset)?;
    let ckpts = args.ckpts.resolve_for(&methods)?;
    let m = Evaluation {
        ctx: &ctx,
        preset: &preset,
        data: &data,
        split,
        part: &args.part,
        ckpts: &ckpts,
        conditions: &conditions,
        skinner: &skinner,
    }
    .run_sampled(&methods, args.stochastic, args.samples as usize, &args.out)?;
    println!("{}", m.table());
    if let Some(table) =
        crate::eval::paired::paired_table(&m.results, &crate::eval::paired::PAPER_PAIRS)
    {
        println!("{table}");
    }
    println!("wrote {}", args.out.join("metrics.json").display());
    if methods.contains(&Method::LatentAct) || methods.contains(&Method::LatentActExpected) {
        let table = crate::pipeline::write_indexer_stats(
            &ctx,
            &preset,
            &data,
            split,
            &args.part,
            &args.ckpts.resolve()?,
            &args.out,
        )?;
        println!("{table}");
    }
    Ok(())
}
