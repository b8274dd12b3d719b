//! InterPred (SPEC §4, paper §3.3): the InterCode decoder's architecture fed
//! the Indexer's codes and the test-time inputs.
//!
//! Memory per frame = `memory_proj` Linear(D + image + goal + text + 32 →
//! D) + ReLU over \[Σ_q `codebook_q[code_q,t]` (the frozen InterCode codebook),
//! first-frame image features, goal features (interp) or the learned
//! `goal_unknown` (forecast), text, contact-module features
//! (`contact_module`) of the first contact point, repeated over T\];
//! learned queries `decoder.queries` (T, D); one decoder layer
//! `decoder.layers.0` (1 head, FFN 4D, dropout 0.2); `pose_head`,
//! `contact_head`. Trained after InterCode with its codebook frozen, on the
//! codes the frozen InterCode encoder assigns to the true trajectory (argmin),
//! as the official code does (`train.py --decoder_only --load_indices`, the
//! indices of `compute_indices.py`); at test time it is fed the Indexer's
//! codes instead. So InterPred and the Indexer train independently.
//!
//! The frozen InterCode lives in its own all-frozen store: InterPred's
//! checkpoint holds InterPred alone.

use std::sync::Arc;

use crate::autograd::{Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, DeviceRng, HostRng, Mode, ParamStore};
use crate::optim::AdamW;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::contact_module::{ContactModule, GridRange, FEATURES};
use super::decoder::{MemoryPositions, MemoryProjection, Part, QueryDecoder, TrajectoryHeads};
use super::indexer::IndexerNet;
use super::inputs::{step_rng, Choices, ClipInputs};
use super::intercode::InterCode;
use super::losses::{read_terms, trajectory_losses, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::text_prior::{with_prior, TextPrior};
use super::{Conditioning, Predict, Prediction, Preset, StepReport, SteppedModel};

pub struct InterPredNet {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    pub store: ParamStore,
    contact: ContactModule,
    memory: MemoryProjection,
    decoder: QueryDecoder,
    heads: TrajectoryHeads,
    positions: MemoryPositions,
}

impl InterPredNet {
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        seed: u64,
    ) -> Result<InterPredNet> {
        let d = preset.d_model;
        let mut store = ParamStore::new();
        let rng = &mut HostRng::new(seed);
        let s = &mut store;
        let contact = ContactModule::new(
            ctx,
            s,
            rng,
            "contact_module",
            range,
            (preset.contact_unknown, preset.contact_volume),
        )?;
        s.add_learned(ctx, rng, "goal_unknown", &[dims.image], 0.1)?;
        let memory = MemoryProjection::new(
            ctx,
            s,
            rng,
            "memory_proj",
            &[d, dims.image, dims.image, dims.text, FEATURES],
            d,
        )?;
        let decoder = QueryDecoder::new(
            ctx,
            s,
            rng,
            "decoder",
            preset.frames,
            d,
            0.2,
            preset.query_init,
        )?;
        let heads = TrajectoryHeads::new(ctx, s, rng, "", d, dims.pose, dims.vertices)?;
        let positions = MemoryPositions::new(
            ctx,
            s,
            "memory_positions",
            preset.frames,
            d,
            preset.memory_positions,
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        TextPrior::register(ctx, s, dims.text, preset.frames * dims.pose)?;
        Ok(InterPredNet {
            positions,
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
            contact,
            memory,
            decoder,
            heads,
        })
    }

    /// latents [B, T, D] (a constant) and a batch that has gone through
    /// this net's `Normalizer` -> (standardised trajectory, contact logits).
    pub fn forward(
        &self,
        p: &Bound,
        tape: &Tape,
        latents: &Tensor,
        batch: &ClipBatch,
        choices: &Choices,
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        let (b, t, d) = (batch.len(), self.preset.frames, self.preset.d_model);
        if latents.shape() != [b, t, d] || batch.frames != t || batch.dims != self.dims {
            return Err(shape_err(
                "interpred",
                format!(
                    "latents {:?}, batch T = {} dims {:?}; the model needs [{b}, {t}, {d}], \
                     T = {t}, dims {:?}",
                    latents.shape(),
                    batch.frames,
                    batch.dims,
                    self.dims
                ),
            ));
        }
        let inp = ClipInputs::build(
            &self.store,
            p,
            tape,
            batch,
            choices,
            &self.contact,
            "goal_unknown",
            self.preset.goal_input,
        )?;
        let z = tape.constant(latents.clone());
        let memory = self.memory.forward(
            p,
            &[
                Part::Frame(&z),
                Part::Clip(&inp.image),
                Part::Clip(&inp.goal),
                Part::Clip(&inp.text),
                Part::Clip(&inp.contact),
            ],
        )?;
        let memory = self.positions.add(p, &memory)?;
        let h = self.decoder.forward(p, &memory, mode)?;
        let out = self.heads.forward(p, &h)?;
        with_prior(&self.store, tape, batch, out)
    }
}

/// How LatentAct turns the Indexer's distribution over codes into the
/// latents InterPred decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CodeDecoding {
    /// The most likely code of every quantizer at every frame, or a Gumbel
    /// sample of it when the conditioning asks for one (the official test
    /// path, `utils/eval_fn.py:prior_forward_pass`).
    Argmax,
    /// OUR CHOICE, beside the official one: `Σ_k p(k) · codebook[k]` per
    /// quantizer, the latent of least squared error under the Indexer's
    /// distribution. Where the Indexer is unsure (quantizers 1–5 sit near
    /// their code frequencies, docs/model-diagnosis.md item 26) argmax
    /// decodes one arbitrary mode; this decodes their mean. It has no
    /// sample: `stochastic` leaves it unchanged.
    Expected,
    /// An oracle, the two-stage route's ceiling: the codes the frozen
    /// InterCode encoder assigns to the true trajectory (what InterPred is
    /// trained on), so the Indexer is bypassed. It reads the ground truth.
    TrueCodes,
}

/// The codebook latents [B, T, D] of the Indexer's codes.
fn latents(
    intercode: &mut InterCode,
    indexer: &IndexerNet,
    batch: &ClipBatch,
    choices: &Choices,
    decoding: CodeDecoding,
    sample: Option<&mut DeviceRng>,
) -> Result<Tensor> {
    let codes = match decoding {
        CodeDecoding::Expected => {
            return indexer.expected_latents(batch, choices, &intercode.rvq, &intercode.store)
        }
        CodeDecoding::TrueCodes => intercode.encoder_codes(batch)?,
        CodeDecoding::Argmax => indexer.predict_codes(batch, choices, sample)?,
    };
    let (b, t, d) = (batch.len(), batch.frames, indexer.preset.d_model);
    intercode
        .rvq
        .decode(&intercode.store, &codes)?
        .reshape(&[b, t, d])
}

/// InterPred's training stage: the network plus the frozen InterCode
/// (encoder, for the codes of the true trajectory, and codebook).
pub struct InterPredStage {
    pub net: InterPredNet,
    pub intercode: InterCode,
}

impl InterPredStage {
    /// The codebook latents [B, T, D] of the codes the frozen encoder gives
    /// the true trajectories.
    fn true_latents(&mut self, batch: &ClipBatch) -> Result<Tensor> {
        let codes = self.intercode.encoder_codes(batch)?;
        let (b, t, d) = (batch.len(), batch.frames, self.net.preset.d_model);
        self.intercode
            .rvq
            .decode(&self.intercode.store, &codes)?
            .reshape(&[b, t, d])
    }
}

impl SteppedModel for InterPredStage {
    const NAME: &'static str = "interpred";
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        Some(&mut self.net.weights)
    }
    fn store(&self) -> &ParamStore {
        &self.net.store
    }
    fn store_mut(&mut self) -> &mut ParamStore {
        &mut self.net.store
    }
    fn step(
        &mut self,
        batch: &ClipBatch,
        train: Option<(&mut AdamW, f64, &mut Mode)>,
    ) -> Result<StepReport> {
        let ctx = self.net.store.get("goal_unknown")?.ctx().clone();
        let norm = Normalizer::read(&self.net.store)?;
        let raw = batch;
        let batch = &norm.batch(raw);
        let mut targets = Targets::standardized(&ctx, batch, &norm)?;
        let tape = Tape::new();
        let p = self.net.store.bind(&tape);
        match train {
            Some((opt, lr, mode)) => {
                let mut host = step_rng(mode);
                let choices = Choices::train(batch.len(), &mut host, self.net.preset.trained_for);
                targets.sample_keypoint_frames(&mut host);
                let z = self.true_latents(raw)?;
                let (traj, logits) = self.net.forward(&p, &tape, &z, batch, &choices, mode)?;
                let terms = trajectory_losses(&traj, &logits, &targets, &self.net.weights)?;
                let total = terms.total()?;
                let grads = tape.backward(&total)?;
                opt.update(&p.grads_for_update(&grads), lr)?;
                let (total, terms) = read_terms(&terms, &total)?;
                Ok(StepReport {
                    total,
                    terms,
                    codebook: Vec::new(),
                })
            }
            None => {
                let choices = Choices::validation(batch.len(), self.net.preset.trained_for);
                let z = self.true_latents(raw)?;
                let (terms, total) = tape.no_grad(|| -> Result<_> {
                    let (traj, logits) =
                        self.net
                            .forward(&p, &tape, &z, batch, &choices, &mut Mode::eval())?;
                    let terms = trajectory_losses(&traj, &logits, &targets, &self.net.weights)?;
                    let total = terms.total()?;
                    Ok((terms, total))
                })?;
                let (total, terms) = read_terms(&terms, &total)?;
                Ok(StepReport {
                    total,
                    terms,
                    codebook: Vec::new(),
                })
            }
        }
    }
}

/// LatentAct at test time: Indexer → codebook latents → InterPred.
pub struct LatentActPredictor {
    pub intercode: InterCode,
    pub indexer: IndexerNet,
    pub interpred: InterPredNet,
    /// Counters of stochastic code sampling (advanced by every draw).
    pub rng: DeviceRng,
    pub decoding: CodeDecoding,
}

impl LatentActPredictor {
    /// The prediction as device tensors, not yet read back: the web reads
    /// them with `DevicePrediction::read_async` (a page cannot wait).
    pub fn predict_on_device(
        &mut self,
        batch: &ClipBatch,
        cond: Conditioning,
    ) -> Result<DevicePrediction> {
        let choices = Choices::fixed(batch.len(), cond);
        let sample = cond.stochastic.then_some(&mut self.rng);
        let z = latents(
            &mut self.intercode,
            &self.indexer,
            batch,
            &choices,
            self.decoding,
            sample,
        )?;
        let norm = Normalizer::read(&self.interpred.store)?;
        let batch = &norm.batch(batch);
        let tape = Tape::new();
        let p = self.interpred.store.bind(&tape);
        let (traj, logits) = tape.no_grad(|| {
            self.interpred
                .forward(&p, &tape, &z, batch, &choices, &mut Mode::eval())
        })?;
        Ok(DevicePrediction {
            frames: batch.frames,
            trajectory: traj.value.clone(),
            contact_logits: logits.value.clone(),
            norm,
        })
    }
}

/// A prediction still on the device: the normalised trajectory, the contact
/// logits, and the statistics that map the trajectory back to raw units.
pub struct DevicePrediction {
    pub frames: usize,
    pub trajectory: Tensor,
    pub contact_logits: Tensor,
    pub norm: Normalizer,
}

impl DevicePrediction {
    /// Reads the prediction back (native: waits for the device).
    pub fn read(&self) -> Result<Prediction> {
        let trajectory = self.trajectory.to_vec()?;
        let contact_logits = self.contact_logits.to_vec()?;
        Ok(self.finish(trajectory, contact_logits))
    }

    /// `read` as a future (the web's way).
    pub async fn read_async(&self) -> Result<Prediction> {
        let trajectory = self.trajectory.to_vec_async().await?;
        let contact_logits = self.contact_logits.to_vec_async().await?;
        Ok(self.finish(trajectory, contact_logits))
    }

    fn finish(&self, mut trajectory: Vec<f32>, contact_logits: Vec<f32>) -> Prediction {
        self.norm.trajectory_to_raw(&mut trajectory);
        Prediction {
            frames: self.frames,
            trajectory,
            contact_logits,
        }
    }
}

impl Predict for LatentActPredictor {
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction> {
        self.predict_on_device(batch, cond)?.read()
    }
}
