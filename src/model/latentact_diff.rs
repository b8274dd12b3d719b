//! LatentAct-Diff (paper §4.1): InterPred replaced by MDM's iterative
//! denoiser in the InterCode codebook's latent space, followed by the
//! frozen InterCode decoder.
//!
//! x0 per clip is [T, D]: the per-frame sum over quantizers of the code
//! embeddings the frozen InterCode encoder assigns to the true trajectory
//! (what InterPred is fed in training, `InterPredStage::true_latents`).
//! The denoiser is HCTDiff's network (`TransEnc`, MDM's `trans_enc` at
//! `Preset::hctdiff`'s size) with input and output width D, its condition
//! the clip-level inputs InterPred's memory has besides the codes: the
//! first image, the goal image (interp) or the learned `goal_unknown`
//! (forecast), the text, and the contact module's 32 features of the first
//! contact point. Classifier-free guidance as HCTDiff's: the condition
//! zeroed for 10% of the samples, DDIM-50 with scale 2.5 at prediction.
//!
//! Loss: MSE(x̂0, x0) (the "L2 on the denoised embedding") plus the §3.3
//! losses (`trajectory_losses`, InterPred's default weights) on what the
//! frozen InterCode decoder decodes from x̂0; the gradients reach the
//! denoiser through the decoder, whose store is all frozen (constants on
//! the tape) and run in evaluation mode, as every frozen dependency here.
//!
//! The decoder's per-frame contact input: InterCode is trained with the
//! true contact point of every frame, which a prediction does not have;
//! here it gets the first contact point on every frame (the one input
//! InterPred and HCTDiff see), in training and prediction alike.
//!
//! The Indexer: the paper says LatentAct-Diff "uses same InterCode &
//! Indexer as LatentAct but different InterPred, i.e., an iterative
//! denoising model from MDM instead of a single step prediction". OUR
//! CHOICE: the denoiser generates the latent itself, so the Indexer's codes
//! are not an input here; the Indexer's role, choosing the latent from the
//! conditioning, is what the denoiser does, and the paper's text gives no
//! way the two combine (conditioning the denoiser on the Indexer's latent
//! would be a third design). Only InterCode's codebook space and decoder
//! are shared with LatentAct.
//!
//! No action prior of its own: the frozen decoder adds InterCode's.

use std::sync::Arc;

use crate::autograd::{shape::concat, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::diffusion::{
    sample, x0_loss, CondDropout, Denoiser, NoiseSchedule, SamplerConfig, STEPS,
};
use crate::nn::{Bound, DeviceRng, HostRng, Mode, ParamStore};
use crate::optim::AdamW;
use crate::runtime::{Context, Result, Tensor};

use super::clip_encoder::check_batch;
use super::contact_module::{ContactModule, GridRange, FEATURES};
use super::hctdiff::{
    prediction_stream, training_draws, validation_draws, TransEnc, SAMPLE_SEED, X0_WEIGHT,
};
use super::inputs::{Choices, ClipInputs};
use super::intercode::InterCode;
use super::losses::{read_terms, trajectory_losses, LossTerms, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::{Conditioning, Predict, Prediction, Preset, StepReport, SteppedModel};

/// Width of the condition: image + goal + text + the contact module's 32.
pub fn condition_width(dims: &FeatureDims) -> usize {
    2 * dims.image + dims.text + FEATURES
}

pub struct LatentActDiff {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    /// The denoiser's own (trainable) parameters: its checkpoint.
    pub store: ParamStore,
    /// The frozen InterCode: encoder and codebook give x0, the decoder
    /// decodes samples.
    pub intercode: InterCode,
    /// How `predict` samples (DDIM with the preset's `sampling_steps`, η = 0,
    /// guidance 2.5).
    pub sampler: SamplerConfig,
    /// Deterministic predictions sample from a fresh stream of this seed.
    pub seed: u32,
    /// Stochastic predictions continue this stream (starting at `seed`).
    pub rng: DeviceRng,
    pub cond_dropout: CondDropout,
    pub schedule: NoiseSchedule,
    q_table: Tensor,
    contact: ContactModule,
    net: TransEnc,
    ctx: Arc<Context>,
}

impl LatentActDiff {
    /// A fresh denoiser over the latent space of `intercode` (frozen).
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        intercode: InterCode,
        seed: u64,
    ) -> Result<LatentActDiff> {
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
        let net = TransEnc::new(
            ctx,
            s,
            rng,
            preset.hctdiff,
            preset.frames,
            preset.d_model,
            condition_width(&dims),
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        let schedule = NoiseSchedule::cosine(STEPS)?;
        Ok(LatentActDiff {
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
            intercode,
            sampler: SamplerConfig::ddim(preset.sampling_steps),
            seed: SAMPLE_SEED,
            rng: DeviceRng::new(SAMPLE_SEED),
            cond_dropout: CondDropout::default(),
            q_table: schedule.q_table(ctx)?,
            schedule,
            contact,
            net,
            ctx: ctx.clone(),
        })
    }

    /// The condition [B, condition_width] of a batch standardised by this
    /// store's `Normalizer`.
    pub fn condition(
        &self,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
    ) -> Result<Var> {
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
        concat(&[&inp.image, &inp.goal, &inp.text, &inp.contact], 1)
    }

    /// x0 [B, T, D]: the summed code embeddings of the codes the frozen
    /// encoder gives the true trajectories (raw batch).
    fn true_latents(&mut self, raw: &ClipBatch) -> Result<Tensor> {
        let codes = self.intercode.encoder_codes(raw)?;
        let (b, t, d) = (raw.len(), raw.frames, self.preset.d_model);
        self.intercode
            .rvq
            .decode(&self.intercode.store, &codes)?
            .reshape(&[b, t, d])
    }

    /// The x0 MSE and the §3.3 terms of the decoded x̂0. `ic_batch` and
    /// `targets` are in InterCode's standardised units.
    #[allow(clippy::too_many_arguments)]
    fn losses(
        &self,
        tape: &Tape,
        x0_hat: &Var,
        x0: &Tensor,
        ic_batch: &ClipBatch,
        choices: &Choices,
        targets: &Targets,
    ) -> Result<LossTerms> {
        let ic = self.intercode.store.bind(tape);
        let (traj, logits) = self.intercode.decode_latents(
            &ic,
            tape,
            x0_hat,
            ic_batch,
            choices,
            &mut Mode::eval(),
        )?;
        let mut terms = trajectory_losses(&traj, &logits, targets, &self.weights)?;
        terms.push("x0", x0_loss(x0_hat, x0)?, X0_WEIGHT);
        Ok(terms)
    }

    /// Samples latents by `self.sampler` from `rng` (advanced) and decodes
    /// them (raw units); `cond` None samples the unconditional model.
    pub fn sample(
        &self,
        batch: &ClipBatch,
        cond: Option<Conditioning>,
        rng: &mut DeviceRng,
    ) -> Result<Prediction> {
        check_batch("latentact-diff", batch, self.preset.frames, &self.dims)?;
        let (b, frames) = (batch.len(), batch.frames);
        // The decoder's image input follows the conditioning's variant.
        let choices = Choices::fixed(
            b,
            cond.unwrap_or(Conditioning {
                setting: super::Setting::Forecast,
                variant: super::Variant::Hand,
                stochastic: false,
            }),
        );
        let condition = match cond {
            None => None,
            Some(_) => {
                let norm = Normalizer::read(&self.store)?;
                let batch = &norm.batch(batch);
                let tape = Tape::new();
                let p = self.store.bind(&tape);
                Some(
                    tape.no_grad(|| self.condition(&p, &tape, batch, &choices))?
                        .value,
                )
            }
        };
        let z = sample(
            &self.ctx,
            self,
            &self.schedule,
            &[b, frames, self.preset.d_model],
            condition.as_ref(),
            &self.sampler,
            rng,
        )?;
        let ic_norm = Normalizer::read(&self.intercode.store)?;
        let ic_batch = &ic_norm.batch(batch);
        let tape = Tape::new();
        let ic = self.intercode.store.bind(&tape);
        let (traj, logits) = tape.no_grad(|| {
            self.intercode.decode_latents(
                &ic,
                &tape,
                &tape.constant(z),
                ic_batch,
                &choices,
                &mut Mode::eval(),
            )
        })?;
        let mut trajectory = traj.value.to_vec()?;
        ic_norm.trajectory_to_raw(&mut trajectory);
        Ok(Prediction {
            frames,
            trajectory,
            contact_logits: logits.value.to_vec()?,
        })
    }
}

impl Denoiser for LatentActDiff {
    fn params(&self) -> &ParamStore {
        &self.store
    }

    fn predict_x0(
        &self,
        p: &Bound,
        x_t: &Var,
        t: &Tensor,
        cond: Option<&Var>,
        mode: &mut Mode,
    ) -> Result<Var> {
        self.net.forward(p, x_t, t, cond, mode)
    }
}

impl SteppedModel for LatentActDiff {
    const NAME: &'static str = "latentact-diff";
    fn loss_weights_mut(&mut self) -> Option<&mut LossWeights> {
        Some(&mut self.weights)
    }
    fn store(&self) -> &ParamStore {
        &self.store
    }
    fn store_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }
    fn step(
        &mut self,
        raw: &ClipBatch,
        train: Option<(&mut AdamW, f64, &mut Mode)>,
    ) -> Result<StepReport> {
        check_batch("latentact-diff", raw, self.preset.frames, &self.dims)?;
        let x0 = self.true_latents(raw)?;
        let norm = Normalizer::read(&self.store)?;
        let batch = &norm.batch(raw);
        // The decoder's inputs and outputs are in InterCode's units.
        let ic_norm = Normalizer::read(&self.intercode.store)?;
        let ic_batch = &ic_norm.batch(raw);
        let mut targets = Targets::standardized(&self.ctx, ic_batch, &ic_norm)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (terms, total) = match train {
            Some((opt, lr, mode)) => {
                let (choices, n) = training_draws(
                    &self.schedule,
                    &self.q_table,
                    &x0,
                    &mut targets,
                    mode,
                    self.preset.trained_for,
                )?;
                let cond = self.condition(&p, &tape, batch, &choices)?;
                let cond = self.cond_dropout.apply(&cond, mode)?;
                let x0_hat =
                    self.net
                        .forward(&p, &tape.constant(n.x_t), &n.t, Some(&cond), mode)?;
                let terms = self.losses(&tape, &x0_hat, &x0, ic_batch, &choices, &targets)?;
                let total = terms.total()?;
                let grads = tape.backward(&total)?;
                opt.update(&p.grads_for_update(&grads), lr)?;
                (terms, total)
            }
            None => {
                let (choices, n) =
                    validation_draws(&self.schedule, &self.q_table, &x0, self.preset.trained_for)?;
                tape.no_grad(|| -> Result<_> {
                    let mode = &mut Mode::eval();
                    let cond = self.condition(&p, &tape, batch, &choices)?;
                    let x0_hat =
                        self.net
                            .forward(&p, &tape.constant(n.x_t), &n.t, Some(&cond), mode)?;
                    let terms = self.losses(&tape, &x0_hat, &x0, ic_batch, &choices, &targets)?;
                    let total = terms.total()?;
                    Ok((terms, total))
                })?
            }
        };
        let (total, terms) = read_terms(&terms, &total)?;
        Ok(StepReport {
            total,
            terms,
            codebook: Vec::new(),
        })
    }
}

impl Predict for LatentActDiff {
    /// A decoded DDIM sample under `cond`, seeded as HCTDiff's: a fresh
    /// stream of `seed` every call, or with `cond.stochastic` the
    /// continuing `rng` stream.
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction> {
        let mut rng = prediction_stream(self.seed, self.rng, cond.stochastic);
        let out = self.sample(batch, Some(cond), &mut rng)?;
        if cond.stochastic {
            self.rng = rng;
        }
        Ok(out)
    }
}
