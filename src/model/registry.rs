//! Building models by name: the one place the trainer, evaluator and CLI
//! construct models (and load the checkpoints a stage depends on).
//!
//! CONTRACT (development): the models helper replaces the bodies; the
//! signatures are what the training/CLI helper calls.

use std::path::PathBuf;
use std::sync::Arc;

use crate::data::Dataset;
use crate::runtime::Context;

use super::{Predict, Preset, Stage};

/// The four trainable models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ModelKind {
    InterCode,
    Indexer,
    InterPred,
    HctFormer,
}

impl ModelKind {
    pub const ALL: [ModelKind; 4] = [
        ModelKind::InterCode,
        ModelKind::Indexer,
        ModelKind::InterPred,
        ModelKind::HctFormer,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::InterCode => "intercode",
            ModelKind::Indexer => "indexer",
            ModelKind::InterPred => "interpred",
            ModelKind::HctFormer => "hctformer",
        }
    }

    pub fn parse(s: &str) -> anyhow::Result<ModelKind> {
        ModelKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown model {s:?}: expected intercode, indexer, interpred or hctformer"
                )
            })
    }
}

/// The methods of the evaluation table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Indexer + InterPred over the frozen InterCode codebook.
    LatentAct,
    HctFormer,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::LatentAct => "LatentAct",
            Method::HctFormer => "HCTFormer",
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
}

/// A freshly initialised model of `kind` (seeded), ready to train on the
/// train part of `train_clips` of `data`. Stages that build on an earlier
/// stage (Indexer and InterPred on InterCode, InterPred on the Indexer) load
/// it from `deps`, frozen; a missing dependency is an error naming the flag.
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
    let _ = (ctx, preset, data, train_clips, deps, seed);
    anyhow::bail!(
        "model {} is not built yet (development contract)",
        kind.name()
    )
}

/// A predictor of `method` with every checkpoint it needs loaded from
/// `ckpts` (LatentAct: intercode, indexer, interpred; HCTFormer: hctformer).
pub fn build_predictor(
    ctx: &Arc<Context>,
    method: Method,
    preset: &Preset,
    data: &Dataset,
    ckpts: &Checkpoints,
) -> anyhow::Result<Box<dyn Predict>> {
    let _ = (ctx, preset, data, ckpts);
    anyhow::bail!(
        "method {} is not built yet (development contract)",
        method.name()
    )
}
