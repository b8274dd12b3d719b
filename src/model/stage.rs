//! The contract between the models and the trainer / evaluator.

use super::losses::LossWeights;
use crate::data::ClipBatch;
use crate::nn::{Mode, ParamStore};
use crate::optim::AdamW;
use crate::runtime::Result;

/// What one step measured (host scalars, read back once per step).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Weighted total loss (what was minimised).
    pub total: f32,
    /// Unweighted loss terms by name ("pose", "pose_split", "commit",
    /// "contact", "index_ce", ...), in a fixed order per model.
    pub terms: Vec<(String, f32)>,
    /// One entry per quantizer (empty for models without a codebook).
    pub codebook: Vec<CodebookStats>,
}

/// Codebook use over one batch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CodebookStats {
    /// Fraction of the K codes picked at least once.
    pub usage: f32,
    /// exp(entropy) of the picked-code histogram.
    pub perplexity: f32,
}

/// A trainable model. Implementations keep every piece of state in
/// `params()` (frozen tensors for non-gradient state), so checkpointing the
/// store and the optimiser is a full resume.
pub trait Stage {
    /// "intercode", "indexer", "interpred", "hctformer", "hctdiff" or
    /// "latentact-diff".
    fn name(&self) -> &'static str;
    fn params(&self) -> &ParamStore;
    fn params_mut(&mut self) -> &mut ParamStore;
    /// One optimisation step: forward, backward, `opt.update(.., lr)`, and
    /// any non-gradient update (EMA codebook, dead-code reset). `mode` is in
    /// training mode and carries the dropout / Gumbel RNG stream.
    fn train_step(
        &mut self,
        batch: &ClipBatch,
        opt: &mut AdamW,
        lr: f64,
        mode: &mut Mode,
    ) -> Result<StepReport>;
    /// The same loss terms in evaluation mode, with no update.
    fn eval_loss(&mut self, batch: &ClipBatch) -> Result<StepReport>;
    /// The weights of the trajectory losses, for models that have them
    /// (not the Indexer, whose loss is a cross-entropy).
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        None
    }
}

/// A model whose training and evaluation steps are one function: `step`
/// with `Some((optimiser, lr, mode))` trains, with `None` evaluates. Such a
/// model is a `Stage` without further code.
pub trait SteppedModel {
    const NAME: &'static str;
    fn store(&self) -> &ParamStore;
    fn store_mut(&mut self) -> &mut ParamStore;
    fn step(
        &mut self,
        batch: &ClipBatch,
        train: Option<(&mut AdamW, f64, &mut Mode)>,
    ) -> Result<StepReport>;
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        None
    }
}

impl<M: SteppedModel> Stage for M {
    fn name(&self) -> &'static str {
        M::NAME
    }
    fn params(&self) -> &ParamStore {
        self.store()
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        self.store_mut()
    }
    fn train_step(
        &mut self,
        batch: &ClipBatch,
        opt: &mut AdamW,
        lr: f64,
        mode: &mut Mode,
    ) -> Result<StepReport> {
        self.step(batch, Some((opt, lr, mode)))
    }
    fn eval_loss(&mut self, batch: &ClipBatch) -> Result<StepReport> {
        self.step(batch, None)
    }
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        SteppedModel::loss_weights_mut(self)
    }
}

/// Forecasting (first image only) or interpolation (also the goal image).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Setting {
    Forecast,
    Interp,
}

/// Image features with the hand visible or with the hand removed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Variant {
    Hand,
    NoHand,
}

impl Setting {
    pub fn name(self) -> &'static str {
        match self {
            Setting::Forecast => "forecast",
            Setting::Interp => "interp",
        }
    }
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Hand => "hand",
            Variant::NoHand => "nohand",
        }
    }
}

/// The test-time inputs a prediction uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conditioning {
    pub setting: Setting,
    pub variant: Variant,
    /// Gumbel-sample the codes (temperature 0.5) instead of argmax.
    pub stochastic: bool,
}

/// Predicted trajectories of a batch of B clips.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    pub frames: usize,
    /// [B, T, 70]
    pub trajectory: Vec<f32>,
    /// [B, T, 778] contact logits (contact = sigmoid > 0.5 = logit > 0).
    pub contact_logits: Vec<f32>,
}

/// A model that predicts trajectories from test-time inputs (LatentAct's
/// Indexer + InterPred, HCTFormer).
pub trait Predict {
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction>;
}
