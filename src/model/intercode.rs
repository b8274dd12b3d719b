//! InterCode (SPEC §4, paper §3.1): a VQ-VAE over interaction trajectories.
//!
//! Encoder: `encoder.input_proj` Linear(70 + 778 → D) + ReLU, one post-norm
//! encoder layer `encoder.layers.0` (1 head, FFN 4D, dropout 0); T tokens
//! (no temporal downsampling). Residual VQ `quantizer.*` (see `rvq`).
//! Decoder: memory = `decoder.memory_proj` Linear(D + image + text + 32 →
//! D) + ReLU per frame over [codes, first-frame image features, text,
//! contact-module features of each frame's contact point
//! (`decoder.contact_module`)]; target = learned queries `decoder.queries`
//! (T, D); one post-norm decoder layer `decoder.layers.0` (1 head, FFN 4D,
//! dropout 0.2); heads `decoder.pose_head` D→128→70 and
//! `decoder.contact_head` D→D→D→778; plus `decoder.code_readout`, a linear
//! map of the clip's mean code to an offset added to every frame (our option,
//! off by default, see `decoder::CodeReadout`).
//!
//! Image variant: each training sample picks hand or hand-removed image
//! features by a coin (see `inputs`); evaluation losses use the hand ones.

use std::sync::Arc;

use crate::autograd::{reduce::reshape, shape::concat, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, HostRng, Linear, Mode, ParamStore, TransformerEncoderLayer};
use crate::ops::matmul::Activation;
use crate::optim::AdamW;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::contact_module::{ContactModule, GridRange, FEATURES};
use super::decoder::{
    CodeReadout, MemoryPositions, MemoryProjection, Part, QueryDecoder, TrajectoryHeads,
};
use super::inputs::{
    contact_rows, first_contact_frames, frame_has_contact, step_rng, Choices, InterCodeImages,
};
use super::losses::{read_terms, trajectory_losses, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::rvq::{codebook_stats, layer_stats, ResidualVq};
use super::text_prior::{with_prior, TextPrior};
use super::{Preset, Stage, StepReport};

pub struct InterCode {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    pub store: ParamStore,
    input_proj: Linear,
    encoder: TransformerEncoderLayer,
    pub rvq: ResidualVq,
    contact: ContactModule,
    memory: MemoryProjection,
    decoder: QueryDecoder,
    heads: TrajectoryHeads,
    positions: MemoryPositions,
    readout: CodeReadout,
    ctx: Arc<Context>,
}

impl InterCode {
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        seed: u64,
    ) -> Result<InterCode> {
        let d = preset.d_model;
        let mut store = ParamStore::new();
        let rng = &mut HostRng::new(seed);
        let s = &mut store;
        let input_proj = Linear::new(
            ctx,
            s,
            rng,
            "encoder.input_proj",
            dims.pose + dims.vertices,
            d,
            true,
        )?;
        let encoder =
            TransformerEncoderLayer::new(ctx, s, rng, "encoder.layers.0", d, 1, 4 * d, 0.0)?;
        let mut rvq = ResidualVq::new(
            ctx,
            s,
            "quantizer",
            preset.quantizers,
            preset.codebook_size,
            d,
        )?;
        rvq.tau = preset.gumbel_tau;
        rvq.dead_code_reset = preset.dead_code_reset;
        let contact = ContactModule::new(
            ctx,
            s,
            rng,
            "decoder.contact_module",
            range,
            (preset.contact_unknown, preset.contact_volume),
        )?;
        let memory = MemoryProjection::new(
            ctx,
            s,
            rng,
            "decoder.memory_proj",
            &[d, dims.image, dims.text, FEATURES],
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
        let heads = TrajectoryHeads::new(ctx, s, rng, "decoder.", d, dims.pose, dims.vertices)?;
        let positions = MemoryPositions::new(
            ctx,
            s,
            "decoder.memory_positions",
            preset.frames,
            d,
            preset.memory_positions,
        )?;
        let readout = CodeReadout::new(
            ctx,
            s,
            "decoder.code_readout.weight",
            d,
            dims.pose,
            preset.code_readout,
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        TextPrior::register(ctx, s, dims.text, preset.frames * dims.pose)?;
        Ok(InterCode {
            readout,
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
            input_proj,
            encoder,
            rvq,
            contact,
            memory,
            decoder,
            heads,
            positions,
            ctx: ctx.clone(),
        })
    }

    fn check_batch(&self, batch: &ClipBatch) -> Result<()> {
        if batch.frames != self.preset.frames || batch.dims != self.dims || batch.is_empty() {
            return Err(shape_err(
                "intercode",
                format!(
                    "batch of {} clips, T = {}, dims {:?}; the model has T = {} and dims {:?}",
                    batch.len(),
                    batch.frames,
                    batch.dims,
                    self.preset.frames,
                    self.dims
                ),
            ));
        }
        Ok(())
    }

    /// The batch through the stored `Normalizer` (and the normaliser).
    fn standardize(&self, batch: &ClipBatch) -> Result<(Normalizer, ClipBatch)> {
        let norm = Normalizer::read(&self.store)?;
        let b = norm.batch(batch);
        Ok((norm, b))
    }

    /// Encoder features [B·T, D] of the batch's (standardised) trajectories
    /// and contacts.
    fn encode(&self, p: &Bound, tape: &Tape, targets: &Targets, mode: &mut Mode) -> Result<Var> {
        let x = concat(
            &[
                &tape.constant(targets.trajectory.clone()),
                &tape.constant(targets.contacts.clone()),
            ],
            2,
        )?;
        let h = self.input_proj.forward_act(p, &x, Activation::Relu)?;
        let h = self.encoder.forward(p, &h, None, mode)?;
        let (b, t, d) = (h.shape()[0], h.shape()[1], h.shape()[2]);
        reshape(&h, &[b * t, d])
    }

    /// Encoder features [B·T, D] in evaluation mode (the quantiser's input;
    /// for codebook diagnostics).
    pub fn encoder_features(&self, batch: &ClipBatch) -> Result<Tensor> {
        self.check_batch(batch)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (norm, batch) = self.standardize(batch)?;
        let batch = &batch;
        let targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let x = tape.no_grad(|| self.encode(&p, &tape, &targets, &mut Mode::eval()))?;
        Ok(x.value)
    }

    /// The codes [B·T] (u32, one tensor per quantizer) the encoder assigns in
    /// evaluation mode (argmin, every quantizer): the Indexer's targets.
    pub fn encoder_codes(&mut self, batch: &ClipBatch) -> Result<Vec<Tensor>> {
        self.check_batch(batch)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (norm, batch) = self.standardize(batch)?;
        let batch = &batch;
        let targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let x = tape.no_grad(|| self.encode(&p, &tape, &targets, &mut Mode::eval()))?;
        self.rvq.encode(&self.store, &x.value)
    }

    fn decode(
        &self,
        p: &Bound,
        tape: &Tape,
        quantized: &Var,
        batch: &ClipBatch,
        choices: &Choices,
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        let frames: Vec<Option<usize>> = frame_has_contact(batch)
            .into_iter()
            .enumerate()
            .map(|(i, known)| known.then_some(i))
            .collect();
        let images = self.preset.intercode_images;
        self.decode_with(p, tape, quantized, batch, (choices, images), &frames, mode)
    }

    /// The decoder fed latents [B, T, D] (on `tape`, so gradients reach
    /// them; this store's parameters are constants when it is frozen) with
    /// only the test-time inputs: the first contact point on every frame
    /// (`first_contact_points`, what InterPred sees) instead of the true
    /// per-frame contact points. `batch` is in this model's standardised
    /// units (`Normalizer::read(&self.store)`); so are the outputs.
    pub fn decode_latents(
        &self,
        p: &Bound,
        tape: &Tape,
        latents: &Var,
        batch: &ClipBatch,
        choices: &Choices,
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        let frames: Vec<Option<usize>> = first_contact_frames(batch)
            .into_iter()
            .flat_map(|f| std::iter::repeat_n(f, batch.frames))
            .collect();
        let images = (choices, InterCodeImages::First);
        self.decode_with(p, tape, latents, batch, images, &frames, mode)
    }

    /// The decoder with each frame's contact taken from frame `frames[i]` of
    /// the batch (`[B·T]`; None: no contact) and the image features `images`
    /// says.
    #[allow(clippy::too_many_arguments)]
    fn decode_with(
        &self,
        p: &Bound,
        tape: &Tape,
        quantized: &Var,
        batch: &ClipBatch,
        images: (&Choices, InterCodeImages),
        frames: &[Option<usize>],
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        let (b, t) = (batch.len(), batch.frames);
        let q = reshape(quantized, &[b, t, self.preset.d_model])?;
        let rows = contact_rows(&self.ctx, batch, frames, &self.contact)?;
        let contact = self.contact.forward(&self.store, p, tape, &rows)?;
        let contact = reshape(&contact, &[b, t, FEATURES])?;
        let image = self.image_input(tape, batch, images)?;
        let text = tape.constant(Tensor::from_slice(
            &self.ctx,
            &batch.text_features,
            &batch.text_shape(),
        )?);
        let memory = self.memory.forward(
            p,
            &[
                Part::Frame(&q),
                image.part(),
                Part::Clip(&text),
                Part::Frame(&contact),
            ],
        )?;
        let memory = self.positions.add(p, &memory)?;
        let h = self.decoder.forward(p, &memory, mode)?;
        let (trajectory, logits) = self.heads.forward(p, &h)?;
        let trajectory = self.readout.add(p, &trajectory, &q)?;
        with_prior(&self.store, tape, batch, (trajectory, logits))
    }

    /// The decoder's image input: each frame's own features for
    /// `InterCodeImages::PerFrame` (InterCode's own training, validation and
    /// reconstruction under the official setting), else the first frame's of
    /// the chosen variant, repeated over T.
    fn image_input(
        &self,
        tape: &Tape,
        batch: &ClipBatch,
        (choices, images): (&Choices, InterCodeImages),
    ) -> Result<ImageInput> {
        if images == InterCodeImages::PerFrame {
            if !batch.has_frame_features() {
                return Err(shape_err(
                    "intercode",
                    "InterCode takes each frame's image features (--intercode-images \
                     per-frame) but the data has none: synthesise it with `data synth \
                     --frame-features`, or pass --intercode-images first"
                        .to_string(),
                ));
            }
            return Ok(ImageInput::Frames(tape.constant(Tensor::from_slice(
                &self.ctx,
                &batch.frame_features,
                &batch.frame_image_shape(),
            )?)));
        }
        Ok(ImageInput::First(tape.constant(Tensor::from_slice(
            &self.ctx,
            &choices.image_rows(batch),
            &batch.image_shape(),
        )?)))
    }

    /// Reconstructions (trajectory `[B,T,70]`, contact logits `[B,T,778]`) in
    /// evaluation mode (argmin codes), on the host.
    pub fn reconstruct(&mut self, batch: &ClipBatch) -> Result<(Vec<f32>, Vec<f32>)> {
        self.check_batch(batch)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (norm, batch) = self.standardize(batch)?;
        let batch = &batch;
        let targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let mode = &mut Mode::eval();
        let (traj, logits) = tape.no_grad(|| -> Result<(Var, Var)> {
            let x = self.encode(&p, &tape, &targets, mode)?;
            let out = self.rvq.forward_eval(&self.store, &x)?;
            let choices = Choices::eval_default(batch.len());
            self.decode(&p, &tape, &out.quantized, batch, &choices, mode)
        })?;
        let mut trajectory = traj.value.to_vec()?;
        norm.trajectory_to_raw(&mut trajectory);
        Ok((trajectory, logits.value.to_vec()?))
    }
}

/// The decoder's image features: per clip (repeated over T) or per frame.
enum ImageInput {
    First(Var),
    Frames(Var),
}

impl ImageInput {
    fn part(&self) -> Part<'_> {
        match self {
            ImageInput::First(v) => Part::Clip(v),
            ImageInput::Frames(v) => Part::Frame(v),
        }
    }
}

/// InterCode's reconstruction of the true trajectory as a `Predict` row:
/// an oracle (it reads the ground truth), the ceiling of the two-stage
/// route — InterPred can do no better than the codes allow.
pub struct Reconstruction(pub InterCode);

impl super::Predict for Reconstruction {
    fn predict(
        &mut self,
        batch: &ClipBatch,
        _cond: super::Conditioning,
    ) -> Result<super::Prediction> {
        let (trajectory, contact_logits) = self.0.reconstruct(batch)?;
        Ok(super::Prediction {
            frames: batch.frames,
            trajectory,
            contact_logits,
        })
    }
}

impl Stage for InterCode {
    fn name(&self) -> &'static str {
        "intercode"
    }
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        Some(&mut self.weights)
    }
    fn params(&self) -> &ParamStore {
        &self.store
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }

    fn train_step(
        &mut self,
        batch: &ClipBatch,
        opt: &mut AdamW,
        lr: f64,
        mode: &mut Mode,
    ) -> Result<StepReport> {
        self.check_batch(batch)?;
        let mut host = step_rng(mode);
        let choices = Choices::draw(batch.len(), &mut host);
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (norm, batch) = self.standardize(batch)?;
        let batch = &batch;
        let mut targets = Targets::standardized(&self.ctx, batch, &norm)?;
        targets.sample_keypoint_frames(&mut host);
        let x = self.encode(&p, &tape, &targets, mode)?;
        let out = self
            .rvq
            .forward_train(&mut self.store, &x, mode, &mut host)?;
        let (traj, logits) = self.decode(&p, &tape, &out.quantized, batch, &choices, mode)?;
        let mut terms = trajectory_losses(&traj, &logits, &targets, &self.weights)?;
        terms.push("commit", out.commit, self.weights.commit);
        let total = terms.total()?;
        let grads = tape.backward(&total)?;
        opt.update(&p.grads_for_update(&grads), lr)?;
        let (total, terms) = read_terms(&terms, &total)?;
        Ok(StepReport {
            total,
            terms,
            codebook: layer_stats(&out.batch_counts, self.preset.quantizers)?,
        })
    }

    fn eval_loss(&mut self, batch: &ClipBatch) -> Result<StepReport> {
        self.check_batch(batch)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (norm, batch) = self.standardize(batch)?;
        let batch = &batch;
        let targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let mode = &mut Mode::eval();
        let choices = Choices::eval_default(batch.len());
        let (terms, total, indices) = tape.no_grad(|| -> Result<_> {
            let x = self.encode(&p, &tape, &targets, mode)?;
            let out = self.rvq.forward_eval(&self.store, &x)?;
            let (traj, logits) = self.decode(&p, &tape, &out.quantized, batch, &choices, mode)?;
            let mut terms = trajectory_losses(&traj, &logits, &targets, &self.weights)?;
            terms.push("commit", out.commit, self.weights.commit);
            let total = terms.total()?;
            Ok((terms, total, out.indices))
        })?;
        let (total, terms) = read_terms(&terms, &total)?;
        let k = self.preset.codebook_size;
        let codebook = indices
            .iter()
            .map(|idx| {
                let mut counts = vec![0u32; k];
                for i in idx.to_vec_u32()? {
                    counts[i as usize] += 1;
                }
                Ok(codebook_stats(&counts))
            })
            .collect::<Result<_>>()?;
        Ok(StepReport {
            total,
            terms,
            codebook,
        })
    }
}
