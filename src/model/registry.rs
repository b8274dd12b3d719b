//! Building models by name: the one place the trainer, evaluator and CLI
//! construct models (and load the checkpoints a stage depends on).
//!
//! Dependencies: a stage that builds on an earlier one (the Indexer and
//! InterPred on InterCode) loads it with
//! `checkpoint::load` into their own networks, whose stores are entirely
//! frozen and kept apart from the stage's trainable store, so a stage's
//! checkpoint holds only its own parameters (and the grid range of its
//! contact module). Predictors load every network they use the same way.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context as _};

use crate::choice::Choice;
use crate::data::{Dataset, FeatureDims};
use crate::nn::{DeviceRng, ParamStore};
use crate::runtime::Context;

use super::contact_module::{ContactUnknown, ContactVolume, GridRange};
use super::hctdiff::HctDiff;
use super::hctformer::HctFormer;
use super::indexer::{IndexerNet, IndexerStage};
use super::inputs::freeze_all;
use super::inputs::{GoalInput, InterCodeImages};
use super::intercode::InterCode;
use super::interpred::{CodeDecoding, InterPredNet, InterPredStage, LatentActPredictor};
use super::latentact_diff::LatentActDiff;
use super::lookup::LookupKey;
use super::normalizer::{NormOptions, Normalizer};
use super::{Predict, Preset, Stage};

/// The trainable models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ModelKind {
    InterCode,
    Indexer,
    InterPred,
    HctFormer,
    /// MDM with HCTFormer's conditioning (`hctdiff`).
    HctDiff,
    /// MDM's denoiser in InterCode's latent space (`latentact-diff`).
    LatentActDiff,
}

impl ModelKind {
    /// Every model `train` knows.
    pub const ALL: [ModelKind; 6] = [
        ModelKind::InterCode,
        ModelKind::Indexer,
        ModelKind::InterPred,
        ModelKind::HctFormer,
        ModelKind::HctDiff,
        ModelKind::LatentActDiff,
    ];

    /// The stages `benchmark` trains, in training order (LatentAct-Diff
    /// after the InterCode it decodes with): all of them.
    pub const BENCHMARKED: [ModelKind; 6] = ModelKind::ALL;

    /// HCTDiff and LatentAct-Diff (`--no-diffusion` leaves them out).
    pub fn is_diffusion(self) -> bool {
        matches!(self, ModelKind::HctDiff | ModelKind::LatentActDiff)
    }

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::InterCode => "intercode",
            ModelKind::Indexer => "indexer",
            ModelKind::InterPred => "interpred",
            ModelKind::HctFormer => "hctformer",
            ModelKind::HctDiff => "hctdiff",
            ModelKind::LatentActDiff => "latentact-diff",
        }
    }

    pub fn parse(s: &str) -> anyhow::Result<ModelKind> {
        ModelKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown model {s:?}: expected intercode, indexer, interpred, hctformer, \
                     hctdiff or latentact-diff"
                )
            })
    }
}

/// The methods of the evaluation table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Indexer + InterPred over the frozen InterCode codebook, the
    /// Indexer's codes taken by argmax (the official test path).
    LatentAct,
    /// The same checkpoints, the codes' expected latent decoded instead
    /// (`CodeDecoding::Expected`, ours).
    LatentActExpected,
    /// InterPred fed the codes the InterCode encoder gives the true
    /// trajectory (an oracle: the two-stage ceiling with InterPred's own
    /// decoder, where `Reconstruction` is InterCode's decoder).
    InterPredTrueCodes,
    HctFormer,
    /// MDM with HCTFormer's conditioning, one guided DDIM-50 sample.
    HctDiff,
    /// MDM's denoiser in InterCode's latent space, one guided DDIM-50
    /// sample decoded by the frozen InterCode decoder.
    LatentActDiff,
    /// The per-action train mean (`lookup`): the floor to beat.
    ActionMean,
    /// The train mean, one trajectory for every clip.
    TrainMean,
    /// InterCode's reconstruction of the true trajectory (an oracle: the
    /// two-stage route's ceiling).
    Reconstruction,
    /// The train clip nearest by the conditioning features (`lookup`).
    Nearest,
    /// A ridge regression of the trajectory on the text (`lookup`).
    TextRidge,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::LatentAct => "LatentAct",
            Method::LatentActExpected => "LatentAct (expected codes)",
            Method::InterPredTrueCodes => "InterPred on true codes (oracle)",
            Method::HctFormer => "HCTFormer",
            Method::HctDiff => "HCTDiff",
            Method::LatentActDiff => "LatentAct-Diff",
            Method::ActionMean => "Action mean",
            Method::TrainMean => "Train mean",
            Method::Reconstruction => "InterCode recon (oracle)",
            Method::Nearest => "NN retrieval",
            Method::TextRidge => "Text ridge",
        }
    }

    /// Whether `Conditioning::stochastic` makes a new sample each call
    /// (`eval --samples`): LatentAct Gumbel-samples its codes, HCTDiff and
    /// LatentAct-Diff continue their noise streams; the others give one
    /// answer.
    pub fn samples(self) -> bool {
        match self {
            Method::LatentAct | Method::HctDiff | Method::LatentActDiff => true,
            // Expected codes and true codes take no sample; the rest are
            // deterministic by construction.
            Method::LatentActExpected
            | Method::InterPredTrueCodes
            | Method::HctFormer
            | Method::ActionMean
            | Method::TrainMean
            | Method::Reconstruction
            | Method::Nearest
            | Method::TextRidge => false,
        }
    }

    /// The lookup table a method is, if it is one (built from train clips,
    /// not from checkpoints).
    pub fn lookup_key(self) -> Option<LookupKey> {
        match self {
            Method::ActionMean => Some(LookupKey::Action),
            Method::TrainMean => Some(LookupKey::Global),
            Method::Nearest => Some(LookupKey::Nearest),
            Method::TextRidge => Some(LookupKey::TextRidge),
            _ => None,
        }
    }
}

/// Trained checkpoints a stage or predictor is built from.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoints {
    pub intercode: Option<PathBuf>,
    pub indexer: Option<PathBuf>,
    pub interpred: Option<PathBuf>,
    pub hctformer: Option<PathBuf>,
    pub hctdiff: Option<PathBuf>,
    pub latentact_diff: Option<PathBuf>,
}

/// A freshly initialised model of `kind` (seeded), ready to train on the
/// train part of `train_clips` of `data`. Stages that build on an earlier
/// stage (the Indexer and InterPred on InterCode) load it from `deps`,
/// frozen; a missing dependency is an error naming the flag.
/// Data-derived constants (the voxel grid's metric range from the train
/// clips) are computed here and stored in the model's ParamStore.
pub fn build_stage(
    ctx: &Arc<Context>,
    kind: ModelKind,
    preset: &Preset,
    data: &Dataset,
    train_clips: &[u32],
    deps: &Checkpoints,
    seed: u64,
) -> anyhow::Result<Box<dyn Stage>> {
    build_stage_with(
        ctx,
        kind,
        preset,
        data,
        train_clips,
        deps,
        seed,
        NormOptions::default(),
    )
}

/// `build_stage` with the standardisation `norm` fitted on the train clips
/// (`Normalizer`; the default standardises inputs and targets).
#[allow(clippy::too_many_arguments)]
pub fn build_stage_with(
    ctx: &Arc<Context>,
    kind: ModelKind,
    preset: &Preset,
    data: &Dataset,
    train_clips: &[u32],
    deps: &Checkpoints,
    seed: u64,
    norm: NormOptions,
) -> anyhow::Result<Box<dyn Stage>> {
    let mut stage = build_fresh(ctx, kind, preset, data, train_clips, deps, seed)?;
    let normalizer = Normalizer::fit(data, train_clips, norm);
    normalizer.store_into(stage.params_mut())?;
    let has_prior = stage.params_mut().get(super::text_prior::WEIGHT).is_ok();
    let batch = (has_prior && !train_clips.is_empty())
        // In the model's own units: standardised text in, standardised
        // trajectory out.
        .then(|| normalizer.batch(&data.batch(train_clips)));
    if let Some(prior) = batch.and_then(|b| norm.text_prior.fit(&b)) {
        if prior.cv_error.is_empty() {
            eprintln!(
                "text prior ({}): fewer than {} distinct texts in the train clips, too few to \
                 fit; the prior stays zero",
                norm.text_prior.name(),
                super::text_prior::MIN_TEXTS
            );
        } else {
            eprintln!(
                "text prior ({}): λ = {} by cross-validation over the train tasks (held-out \
                 error {:.3} of the variance; {:.3} at the weakest λ)",
                norm.text_prior.name(),
                prior.lambda,
                prior.cv_error.iter().cloned().fold(f64::INFINITY, f64::min),
                prior.cv_error.first().copied().unwrap_or(f64::NAN),
            );
        }
        prior.store_into(stage.params_mut())?;
    }
    Ok(stage)
}

fn build_fresh(
    ctx: &Arc<Context>,
    kind: ModelKind,
    preset: &Preset,
    data: &Dataset,
    train_clips: &[u32],
    deps: &Checkpoints,
    seed: u64,
) -> anyhow::Result<Box<dyn Stage>> {
    check_frames(preset, data)?;
    let dims = data.dims();
    let range = train_range(data, train_clips)?;
    Ok(match kind {
        ModelKind::InterCode => Box::new(InterCode::new(ctx, preset, dims, range, seed)?),
        ModelKind::HctFormer => Box::new(HctFormer::new(ctx, preset, dims, range, seed)?),
        ModelKind::HctDiff => Box::new(HctDiff::new(ctx, preset, dims, range, seed)?),
        ModelKind::Indexer => {
            let intercode = load_intercode(ctx, preset, dims, need(&deps.intercode, "intercode")?)?;
            Box::new(IndexerStage {
                net: IndexerNet::new(ctx, preset, dims, range, seed)?,
                intercode,
            })
        }
        ModelKind::InterPred => {
            let intercode = load_intercode(ctx, preset, dims, need(&deps.intercode, "intercode")?)?;
            Box::new(InterPredStage {
                net: InterPredNet::new(ctx, preset, dims, range, seed)?,
                intercode,
            })
        }
        ModelKind::LatentActDiff => {
            let intercode = load_intercode(ctx, preset, dims, need(&deps.intercode, "intercode")?)?;
            Box::new(LatentActDiff::new(
                ctx, preset, dims, range, intercode, seed,
            )?)
        }
    })
}

/// A predictor of `method` with every checkpoint it needs loaded from
/// `ckpts` (LatentAct: intercode, indexer, interpred; HCTFormer: hctformer;
/// HCTDiff: hctdiff; LatentAct-Diff: intercode, latentact-diff).
pub fn build_predictor(
    ctx: &Arc<Context>,
    method: Method,
    preset: &Preset,
    data: &Dataset,
    ckpts: &Checkpoints,
) -> anyhow::Result<Box<dyn Predict>> {
    check_frames(preset, data)?;
    let dims = data.dims();
    Ok(match method {
        Method::LatentAct | Method::LatentActExpected | Method::InterPredTrueCodes => {
            let paths = [
                need(&ckpts.intercode, "intercode")?,
                need(&ckpts.indexer, "indexer")?,
                need(&ckpts.interpred, "interpred")?,
            ];
            let bytes = paths
                .iter()
                .map(|p| crate::checkpoint::read_bytes(p))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let mut m = latentact_from_bytes(
                ctx,
                preset,
                dims,
                LatentActBytes {
                    intercode: (&bytes[0], paths[0]),
                    indexer: (&bytes[1], paths[1]),
                    interpred: (&bytes[2], paths[2]),
                },
            )?;
            m.decoding = match method {
                Method::LatentActExpected => CodeDecoding::Expected,
                Method::InterPredTrueCodes => CodeDecoding::TrueCodes,
                _ => CodeDecoding::Argmax,
            };
            Box::new(m)
        }
        Method::HctFormer => {
            let path = need(&ckpts.hctformer, "hctformer")?;
            let bytes = crate::checkpoint::read_bytes(path)?;
            let preset = preset_of_checkpoint(preset, &bytes, path)?;
            let mut m = HctFormer::new(ctx, &preset, dims, PLACEHOLDER_RANGE, 0)?;
            load_frozen_bytes(&mut m.store, &bytes, path, "hctformer")?;
            Box::new(m)
        }
        Method::HctDiff => {
            let path = need(&ckpts.hctdiff, "hctdiff")?;
            let bytes = crate::checkpoint::read_bytes(path)?;
            let preset = preset_of_checkpoint(preset, &bytes, path)?;
            let mut m = HctDiff::new(ctx, &preset, dims, PLACEHOLDER_RANGE, 0)?;
            load_frozen_bytes(&mut m.store, &bytes, path, "hctdiff")?;
            Box::new(m)
        }
        Method::LatentActDiff => {
            let intercode =
                load_intercode(ctx, preset, dims, need(&ckpts.intercode, "intercode")?)?;
            let path = need(&ckpts.latentact_diff, "latentact-diff")?;
            let bytes = crate::checkpoint::read_bytes(path)?;
            let preset = preset_of_checkpoint(preset, &bytes, path)?;
            let mut m = LatentActDiff::new(ctx, &preset, dims, PLACEHOLDER_RANGE, intercode, 0)?;
            load_frozen_bytes(&mut m.store, &bytes, path, "latentact-diff")?;
            Box::new(m)
        }
        Method::Reconstruction => Box::new(super::intercode::Reconstruction(load_intercode(
            ctx,
            preset,
            dims,
            need(&ckpts.intercode, "intercode")?,
        )?)),
        Method::ActionMean | Method::TrainMean | Method::Nearest | Method::TextRidge => bail!(
            "{} is a lookup table of a split's train clips, not a checkpoint \
             (`Evaluation::run` builds it)",
            method.name()
        ),
    })
}

/// `preset` with the contact module's choices that checkpoint `bytes` was
/// built with (the unknown from its parameter names, the volume from its
/// info; centroid when it names none) and InterCode's image input (first
/// when it names none), so a model loads whatever the flags say.
fn preset_of_checkpoint(preset: &Preset, bytes: &[u8], path: &Path) -> anyhow::Result<Preset> {
    let (names, meta) = crate::checkpoint::read_header(bytes, path)?;
    let mut preset = preset.clone();
    preset.contact_unknown = ContactUnknown::of_checkpoint(&names);
    preset.contact_volume = info_choice(&meta, "contact_volume", ContactVolume::Centroid, path)?;
    preset.goal_input = info_choice(&meta, "goal_input", GoalInput::Slot, path)?;
    preset.intercode_images = info_choice(&meta, "intercode_images", InterCodeImages::First, path)?;
    Ok(preset)
}

/// The choice a checkpoint's info names under `key`, or `absent` for a
/// checkpoint written before the option existed.
fn info_choice<C: Choice>(
    meta: &std::collections::BTreeMap<String, String>,
    key: &str,
    absent: C,
    path: &Path,
) -> anyhow::Result<C> {
    match meta.get(&format!("extra.{key}")) {
        None => Ok(absent),
        Some(name) => {
            C::parse(name).map_err(|e| anyhow::anyhow!("{}: extra.{key}: {e}", path.display()))
        }
    }
}

/// Replaced by the checkpoint's `grid_range` when a model is loaded.
const PLACEHOLDER_RANGE: GridRange = GridRange {
    min: [0.0; 3],
    max: [1.0; 3],
};

fn check_frames(preset: &Preset, data: &Dataset) -> anyhow::Result<()> {
    if data.frames() != preset.frames {
        bail!(
            "dataset {} has T = {} frames per clip but preset {:?} has T = {}",
            data.dir.display(),
            data.frames(),
            preset.name,
            preset.frames
        );
    }
    Ok(())
}

fn need<'a>(path: &'a Option<PathBuf>, flag: &str) -> anyhow::Result<&'a Path> {
    path.as_deref()
        .ok_or_else(|| anyhow::anyhow!("this model needs the {flag} checkpoint (--{flag} PATH)"))
}

/// The metric range of the contact voxel grid: the bounding box of the
/// contact points of the train clips' frames that have contact.
fn train_range(data: &Dataset, train_clips: &[u32]) -> anyhow::Result<GridRange> {
    if train_clips.is_empty() {
        bail!(
            "the train part of {} has no clips (the dataset has {} clips in all): nothing to \
             train on",
            data.dir.display(),
            data.len()
        );
    }
    let (t, v) = (data.frames(), data.dims().vertices);
    let cols = &data.clips;
    let mut points = Vec::new();
    let mut known = Vec::new();
    for &c in train_clips {
        let c = c as usize;
        if c >= cols.len() {
            bail!("train clip {c} is out of range ({} clips)", cols.len());
        }
        for f in 0..t {
            let frame = c * t + f;
            known.push(
                cols.contacts[frame * v..(frame + 1) * v]
                    .iter()
                    .any(|&x| x > 0),
            );
            points.extend_from_slice(&cols.contact_points[frame * 3..frame * 3 + 3]);
        }
    }
    GridRange::from_points(&points, &known)
        .with_context(|| format!("the train clips of {}", data.dir.display()))
}

/// Tensors up to this size keep a host copy when loaded frozen: the
/// statistics, ranges and flags that inference reads on the host.
const HOST_COPY_MAX: usize = 4096;

/// Loads checkpoint bytes into `store` and freezes it, keeping host copies
/// of its small tensors, so that inference never waits on a readback.
fn load_frozen_bytes(
    store: &mut ParamStore,
    bytes: &[u8],
    path: &Path,
    what: &str,
) -> anyhow::Result<()> {
    let (_, mut values) =
        crate::checkpoint::load_model_bytes(bytes, path, &store.tensors, None, what)
            .with_context(|| format!("loading the {what} checkpoint {}", path.display()))?;
    freeze_all(store);
    values.retain(|_, v| v.len() <= HOST_COPY_MAX);
    store.keep_host_copies(values);
    Ok(())
}

pub fn load_intercode(
    ctx: &Arc<Context>,
    preset: &Preset,
    dims: FeatureDims,
    path: &Path,
) -> anyhow::Result<InterCode> {
    let bytes = crate::checkpoint::read_bytes(path)?;
    intercode_from_bytes(ctx, preset, dims, &bytes, path)
}

/// `load_intercode` of checkpoint bytes in memory (`path` names them in errors).
pub fn intercode_from_bytes(
    ctx: &Arc<Context>,
    preset: &Preset,
    dims: FeatureDims,
    bytes: &[u8],
    path: &Path,
) -> anyhow::Result<InterCode> {
    let preset = preset_of_checkpoint(preset, bytes, path)?;
    let mut m = InterCode::new(ctx, &preset, dims, PLACEHOLDER_RANGE, 0)?;
    load_frozen_bytes(&mut m.store, bytes, path, "intercode")?;
    m.rvq
        .check_initialised(&m.store)
        .with_context(|| format!("InterCode checkpoint {}", path.display()))?;
    Ok(m)
}

pub fn load_indexer(
    ctx: &Arc<Context>,
    preset: &Preset,
    dims: FeatureDims,
    path: &Path,
) -> anyhow::Result<IndexerNet> {
    let bytes = crate::checkpoint::read_bytes(path)?;
    indexer_from_bytes(ctx, preset, dims, &bytes, path)
}

/// `load_indexer` of checkpoint bytes in memory.
pub fn indexer_from_bytes(
    ctx: &Arc<Context>,
    preset: &Preset,
    dims: FeatureDims,
    bytes: &[u8],
    path: &Path,
) -> anyhow::Result<IndexerNet> {
    let preset = preset_of_checkpoint(preset, bytes, path)?;
    let mut m = IndexerNet::new(ctx, &preset, dims, PLACEHOLDER_RANGE, 0)?;
    load_frozen_bytes(&mut m.store, bytes, path, "indexer")?;
    Ok(m)
}

/// The checkpoints of one LatentAct, as bytes with the names they go by in errors.
pub struct LatentActBytes<'a> {
    pub intercode: (&'a [u8], &'a Path),
    pub indexer: (&'a [u8], &'a Path),
    pub interpred: (&'a [u8], &'a Path),
}

/// LatentAct from its three checkpoints in memory (what a web page has
/// fetched); the same model `build_predictor` loads from files.
pub fn latentact_from_bytes(
    ctx: &Arc<Context>,
    preset: &Preset,
    dims: FeatureDims,
    ckpts: LatentActBytes,
) -> anyhow::Result<LatentActPredictor> {
    let (ic, ic_path) = ckpts.intercode;
    let (ix, ix_path) = ckpts.indexer;
    let (ip, ip_path) = ckpts.interpred;
    let intercode = intercode_from_bytes(ctx, preset, dims, ic, ic_path)?;
    let indexer = indexer_from_bytes(ctx, preset, dims, ix, ix_path)?;
    let ip_preset = preset_of_checkpoint(preset, ip, ip_path)?;
    let mut interpred = InterPredNet::new(ctx, &ip_preset, dims, PLACEHOLDER_RANGE, 0)?;
    load_frozen_bytes(&mut interpred.store, ip, ip_path, "interpred")?;
    Ok(LatentActPredictor {
        intercode,
        indexer,
        interpred,
        rng: DeviceRng::new(LATENTACT_RNG_SEED),
        decoding: CodeDecoding::Argmax,
    })
}

/// The seed of LatentAct's stochastic code sampling.
const LATENTACT_RNG_SEED: u32 = 0x1a7e;
