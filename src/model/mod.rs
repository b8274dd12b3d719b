//! The LatentAct models (SPEC §4) and the contract the trainer, evaluator
//! and CLI use to drive them.
//!
//! Every model is a `Stage` (trainable on `ClipBatch`es) and the predicting
//! ones are also `Predict`. All state a model needs to resume lives in its
//! `ParamStore` — non-gradient state (EMA codebook sums and counts, the
//! "codebook initialised" flag) as frozen tensors — so a checkpoint of the
//! store is the whole model.

pub mod preset;
pub mod registry;
pub mod stage;
pub mod trajectory;

pub use preset::Preset;
pub use stage::{
    CodebookStats, Conditioning, Predict, Prediction, Setting, Stage, StepReport, SteppedModel,
    Variant,
};

pub mod bench;
pub mod clip_encoder;
pub mod contact_module;
pub mod decoder;
pub mod hctdiff;
pub mod hctformer;
pub mod indexer;
pub mod indexer_stats;
pub mod inputs;
pub mod intercode;
pub mod interpred;
pub mod latentact_diff;
pub mod lookup;
pub mod losses;
pub mod normalizer;
pub mod orientation;
pub mod rvq;
pub mod text_prior;

pub use losses::LossWeights;
