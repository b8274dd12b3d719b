//! HCTDiff, the diffusion baseline of paper §4.1: MDM (Tevet et al., ICLR
//! 2023) over the hand trajectory and its contact map, conditioned on
//! HCTFormer's features {image, text, contact} instead of MDM's CLIP text.
//!
//! Data (x0) per frame: the 70 trajectory dims, standardised as HCTFormer
//! sees them, minus the action prior, and the 778 contacts as 2c − 1 ∈
//! {−1, 1}: 848 values, T frames.
//!
//! Denoiser (MDM's `trans_enc`, layer for layer): `input_process.poseEmbedding`
//! 848 → L per frame; one extra token in front, `emb` = the timestep
//! embedding (`embed_timestep`, sinusoidal + Linear-SiLU-Linear) plus the
//! condition embedding (`embed_cond`, Linear-ReLU-Linear from the
//! `inputs::joint_features` of HCTFormer's `joint_mlp`); MDM's sinusoidal
//! positional encoding over the T + 1 tokens and dropout 0.1;
//! `seqTransEncoder.layers.0..` post-norm encoder layers (GELU, dropout
//! 0.1); the first token dropped, `output_process.poseFinal` L → 848. The
//! first 70 outputs are the pose x0; the other 778 are contact logits ℓ,
//! whose x0 is tanh(ℓ/2) = 2σ(ℓ) − 1, the expected 2c − 1.
//!
//! Training (MDM's): t uniform over 1000 cosine steps, x0 prediction, the
//! condition dropped to zero for 10% of the samples (classifier-free
//! guidance); loss = MSE(x̂0, x0) + the §3.3 trajectory losses
//! (`trajectory_losses`, HCTFormer's weights) on x̂0's trajectory and
//! logits, as MDM adds its geometric losses to the x0 MSE.
//!
//! Prediction: DDIM with the preset's `sampling_steps` (50 by default)
//! from a seeded device stream, guidance scale 2.5 (MDM's default); both
//! are in `sampler`.
//!
//! The action prior (`text_prior`): the diffusion runs on the residual from
//! it, and predictions add it back. The other trajectory models add the
//! prior to their output and learn the residual; for a diffusion model the
//! same split means denoising the residual, so x_T's noise is centred on
//! the prior's trajectory, not on the mean one, and the x0 MSE and §3.3
//! losses are exactly the ones on the full trajectory (the prior cancels).
//! Adding the prior inside the conditional branch only would instead make
//! the unconditional branch learn whole trajectories and the conditional
//! one residuals, and guidance would extrapolate the prior itself. So the
//! unconditional model (s = 0) is the prior plus an unconditional residual:
//! the text still enters through the prior, as it does for every model
//! here; `--text-prior off` stores a zero prior and gives MDM's data space.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, reduce::reshape, shape::concat, shape::slice, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::diffusion::{
    noised, sample, sinusoidal_table, x0_loss, CondDropout, Denoiser, NoiseSchedule, Noised,
    SamplerConfig, TimestepEmbedder, STEPS,
};
use crate::nn::dropout::dropout;
use crate::nn::{
    Bound, DeviceRng, FfnActivation, HostRng, Linear, Mlp, Mode, ParamStore,
    TransformerEncoderLayer,
};
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::shape as ops_shape;
use crate::optim::AdamW;
use crate::runtime::{Context, Result, Tensor};

use super::clip_encoder::check_batch;
use super::contact_module::{ContactModule, GridRange};
use super::inputs::{joint_features, joint_width, step_rng, Choices, TrainedFor};
use super::losses::{read_terms, trajectory_losses, LossTerms, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::preset::DenoiserShape;
use super::text_prior::{prior_trajectory, TextPrior};
use super::{Conditioning, Predict, Prediction, Preset, StepReport, SteppedModel};

/// MDM's dropout, in the positional encoding and every encoder layer.
pub const DROPOUT: f32 = 0.1;
/// The weight of the x0 MSE (MDM's `rot_mse`, weight 1) beside the §3.3 terms.
pub const X0_WEIGHT: f32 = 1.0;
/// The default seed of prediction's sampling stream.
pub const SAMPLE_SEED: u32 = 0xd1ff;
/// The seed of the validation loss's timesteps and noise: every evaluation
/// of a batch draws the same ones, so validation losses compare across
/// epochs and a resumed run validates as a straight one.
const VAL_SEED: u64 = 0x7a1d;

/// One training step's draws, shared by the diffusion models: the
/// per-sample choices, the §3.3 keypoint frames, and x0 [B, ...] noised at
/// uniform timesteps, all from `mode`'s stream (so a resume repeats them).
pub(crate) fn training_draws(
    schedule: &NoiseSchedule,
    q_table: &Tensor,
    x0: &Tensor,
    targets: &mut Targets,
    mode: &mut Mode,
    trained_for: TrainedFor,
) -> Result<(Choices, Noised)> {
    let mut host = step_rng(mode);
    let choices = Choices::train(x0.shape()[0], &mut host, trained_for);
    targets.sample_keypoint_frames(&mut host);
    let n = noised(schedule, q_table, x0, &mut host, &mut mode.rng)?;
    Ok((choices, n))
}

/// The validation loss's draws: the default choices and `VAL_SEED`'s
/// timesteps and noise, the same at every evaluation.
pub(crate) fn validation_draws(
    schedule: &NoiseSchedule,
    q_table: &Tensor,
    x0: &Tensor,
    trained_for: TrainedFor,
) -> Result<(Choices, Noised)> {
    let mut host = HostRng::new(VAL_SEED);
    let mut rng = DeviceRng::new(VAL_SEED as u32);
    let n = noised(schedule, q_table, x0, &mut host, &mut rng)?;
    Ok((Choices::validation(x0.shape()[0], trained_for), n))
}

/// The stream a prediction samples from: a fresh one of `seed` (the same
/// sample every call), or with `stochastic` the continuing `rng`, which the
/// caller stores back after sampling.
pub(crate) fn prediction_stream(seed: u32, rng: DeviceRng, stochastic: bool) -> DeviceRng {
    if stochastic {
        rng
    } else {
        DeviceRng::new(seed)
    }
}

pub struct HctDiff {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    pub store: ParamStore,
    /// How `predict` samples (DDIM with the preset's `sampling_steps`, η = 0,
    /// guidance 2.5).
    pub sampler: SamplerConfig,
    /// Deterministic predictions sample from a fresh stream of this seed.
    pub seed: u32,
    /// Stochastic predictions continue this stream (it starts at `seed`,
    /// so the first stochastic sample is the deterministic one).
    pub rng: DeviceRng,
    /// The training-time condition dropout (MDM: 10%).
    pub cond_dropout: CondDropout,
    pub schedule: NoiseSchedule,
    q_table: Tensor,
    contact: ContactModule,
    net: TransEnc,
    ctx: Arc<Context>,
}

/// MDM's `trans_enc` denoiser network over T frames of `features` values,
/// conditioned on a [B, cond] vector: HCTDiff's over the 848 trajectory
/// and contact values, LatentAct-Diff's over the D-wide codebook latent.
pub(crate) struct TransEnc {
    latent: usize,
    cond_width: usize,
    embed_cond: Mlp,
    embed_timestep: TimestepEmbedder,
    input_process: Linear,
    layers: Vec<TransformerEncoderLayer>,
    output_process: Linear,
    /// MDM's PositionalEncoding [T + 1, L] (a constant, as its buffer).
    positions: Tensor,
    ctx: Arc<Context>,
}

impl TransEnc {
    /// Registers MDM's modules (with its parameter names) in `s`.
    pub(crate) fn new(
        ctx: &Arc<Context>,
        s: &mut ParamStore,
        rng: &mut HostRng,
        shape: DenoiserShape,
        frames: usize,
        features: usize,
        cond_width: usize,
    ) -> Result<TransEnc> {
        let l = shape.latent;
        // An MLP as HCTFormer's joint_mlp reads the same features, but
        // without its final ReLU: the embedding is added to the timestep's
        // (MDM's embed_text is one Linear onto a CLIP vector).
        let embed_cond = Mlp::new(ctx, s, rng, "embed_cond", &[cond_width, l, l], false)?;
        let embed_timestep = TimestepEmbedder::new(ctx, s, rng, "embed_timestep", l, STEPS)?;
        let input_process = Linear::new(
            ctx,
            s,
            rng,
            "input_process.poseEmbedding",
            features,
            l,
            true,
        )?;
        let layers = (0..shape.layers)
            .map(|i| {
                Ok(TransformerEncoderLayer::new(
                    ctx,
                    s,
                    rng,
                    &format!("seqTransEncoder.layers.{i}"),
                    l,
                    shape.heads,
                    shape.ffn,
                    DROPOUT,
                )?
                .with_activation(FfnActivation::Gelu))
            })
            .collect::<Result<_>>()?;
        let output_process =
            Linear::new(ctx, s, rng, "output_process.poseFinal", l, features, true)?;
        let tokens = frames + 1;
        Ok(TransEnc {
            latent: l,
            cond_width,
            embed_cond,
            embed_timestep,
            input_process,
            layers,
            output_process,
            positions: Tensor::from_slice(ctx, &sinusoidal_table(tokens, l), &[1, tokens, l])?,
            ctx: ctx.clone(),
        })
    }

    /// The outputs [B, T, features] for x_t [B, T, features] at timesteps
    /// `t`; `cond` None is the zero condition (MDM's `mask_cond`).
    pub(crate) fn forward(
        &self,
        p: &Bound,
        x_t: &Var,
        t: &Tensor,
        cond: Option<&Var>,
        mode: &mut Mode,
    ) -> Result<Var> {
        let (b, frames, l) = (x_t.shape()[0], x_t.shape()[1], self.latent);
        let null;
        let cond = match cond {
            Some(c) => c,
            None => {
                null = x_t
                    .tape()
                    .constant(Tensor::zeros(&self.ctx, &[b, self.cond_width]));
                &null
            }
        };
        let emb = ag::add(
            &self.embed_timestep.forward(p, t)?,
            &self.embed_cond.forward(p, cond)?,
        )?;
        let x = self.input_process.forward(p, x_t)?;
        let seq = concat(&[&reshape(&emb, &[b, 1, l])?, &x], 1)?;
        let seq = ag::add(&seq, &x_t.tape().constant(self.positions.clone()))?;
        let mut h = dropout(&seq, DROPOUT, mode)?;
        for layer in &self.layers {
            h = layer.forward(p, &h, None, mode)?;
        }
        self.output_process
            .forward(p, &slice(&h, 1, 1, frames + 1)?)
    }
}

impl HctDiff {
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        seed: u64,
    ) -> Result<HctDiff> {
        let feats = dims.pose + dims.vertices;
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
        let net = TransEnc::new(
            ctx,
            s,
            rng,
            preset.hctdiff,
            preset.frames,
            feats,
            joint_width(&dims),
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        TextPrior::register(ctx, s, dims.text, preset.frames * dims.pose)?;
        let schedule = NoiseSchedule::cosine(STEPS)?;
        Ok(HctDiff {
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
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

    /// Values per frame of x0: the trajectory and the contacts.
    pub fn features(&self) -> usize {
        self.dims.pose + self.dims.vertices
    }

    /// The condition [B, image + text + 32] of a (standardised) batch.
    pub fn condition(
        &self,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
    ) -> Result<Var> {
        joint_features(
            &self.ctx,
            &self.store,
            p,
            tape,
            batch,
            choices,
            &self.contact,
        )
    }

    /// The denoiser's outputs for x_t [B, T, 848]: the pose x0 [B, T, 70]
    /// and the contact logits [B, T, 778]. `cond` None is the zero condition.
    fn denoise(
        &self,
        p: &Bound,
        x_t: &Var,
        t: &Tensor,
        cond: Option<&Var>,
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        let out = self.net.forward(p, x_t, t, cond, mode)?;
        let pose = self.dims.pose;
        Ok((
            slice(&out, 2, 0, pose)?,
            slice(&out, 2, pose, self.features())?,
        ))
    }

    /// x0 [B, T, 848] of a (standardised) batch: trajectory − prior, 2c − 1.
    fn x0(&self, batch: &ClipBatch, targets: &Targets) -> Result<(Tensor, Tensor)> {
        let prior = prior_trajectory(&self.store, batch)?.reshape(targets.trajectory.shape())?;
        let residual = ew::sub(&targets.trajectory, &prior)?;
        let signs = ew::unary(
            &ew::unary(&targets.contacts, Unary::MulScalar(2.0))?,
            Unary::AddScalar(-1.0),
        )?;
        Ok((ops_shape::concat(&[&residual, &signs], 2)?, prior))
    }

    /// The x0 MSE and the §3.3 terms of the denoiser's outputs.
    fn losses(
        &self,
        (pose, logits): (Var, Var),
        x0: &Tensor,
        prior: &Tensor,
        targets: &Targets,
    ) -> Result<LossTerms> {
        let trajectory = ag::add(&pose, &pose.tape().constant(prior.clone()))?;
        let mut terms = trajectory_losses(&trajectory, &logits, targets, &self.weights)?;
        let predicted = concat(&[&pose, &contact_x0(&logits)?], 2)?;
        terms.push("x0", x0_loss(&predicted, x0)?, X0_WEIGHT);
        Ok(terms)
    }

    /// Samples the trajectories of `batch` (raw units) by `self.sampler`
    /// from `rng` (advanced by what it draws); `cond` None samples the
    /// unconditional model (the null condition at every step).
    pub fn sample(
        &self,
        batch: &ClipBatch,
        cond: Option<Conditioning>,
        rng: &mut DeviceRng,
    ) -> Result<Prediction> {
        check_batch("hctdiff", batch, self.preset.frames, &self.dims)?;
        let norm = Normalizer::read(&self.store)?;
        let batch = &norm.batch(batch);
        let (b, frames) = (batch.len(), batch.frames);
        let condition = match cond {
            None => None,
            Some(c) => {
                let tape = Tape::new();
                let p = self.store.bind(&tape);
                let choices = Choices::fixed(b, c);
                Some(
                    tape.no_grad(|| self.condition(&p, &tape, batch, &choices))?
                        .value,
                )
            }
        };
        let x = sample(
            &self.ctx,
            self,
            &self.schedule,
            &[b, frames, self.features()],
            condition.as_ref(),
            &self.sampler,
            rng,
        )?;
        let pose = self.dims.pose;
        let prior = prior_trajectory(&self.store, batch)?.reshape(&[b, frames, pose])?;
        let trajectory = ew::add(&ops_shape::slice(&x, 2, 0, pose)?, &prior)?;
        let mut trajectory = trajectory.to_vec()?;
        norm.trajectory_to_raw(&mut trajectory);
        let contacts = ops_shape::slice(&x, 2, pose, self.features())?.to_vec()?;
        Ok(Prediction {
            frames,
            trajectory,
            contact_logits: contacts.into_iter().map(contact_logit).collect(),
        })
    }
}

/// The contact part of x̂0 from the logits: tanh(ℓ/2) = 2σ(ℓ) − 1.
fn contact_x0(logits: &Var) -> Result<Var> {
    ag::tanh(&ag::scale(logits, 0.5)?)
}

/// The logit of a sampled contact value c ∈ [−1, 1] (the inverse of
/// `contact_x0`): ln((1 + c)/(1 − c)); guidance may extrapolate past ±1, so
/// c is clamped first (|ℓ| ≤ 16.6). Contact is c > 0, i.e. ℓ > 0.
fn contact_logit(c: f32) -> f32 {
    let c = c.clamp(-1.0 + 1e-7, 1.0 - 1e-7) as f64;
    ((1.0 + c) / (1.0 - c)).ln() as f32
}

impl Denoiser for HctDiff {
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
        let (pose, logits) = self.denoise(p, x_t, t, cond, mode)?;
        concat(&[&pose, &contact_x0(&logits)?], 2)
    }
}

impl SteppedModel for HctDiff {
    const NAME: &'static str = "hctdiff";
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
        batch: &ClipBatch,
        train: Option<(&mut AdamW, f64, &mut Mode)>,
    ) -> Result<StepReport> {
        check_batch("hctdiff", batch, self.preset.frames, &self.dims)?;
        let norm = Normalizer::read(&self.store)?;
        let batch = &norm.batch(batch);
        let mut targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let (x0, prior) = self.x0(batch, &targets)?;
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
                let out = self.denoise(&p, &tape.constant(n.x_t), &n.t, Some(&cond), mode)?;
                let terms = self.losses(out, &x0, &prior, &targets)?;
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
                    let out = self.denoise(&p, &tape.constant(n.x_t), &n.t, Some(&cond), mode)?;
                    let terms = self.losses(out, &x0, &prior, &targets)?;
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

impl Predict for HctDiff {
    /// A DDIM sample under `cond`: from a fresh stream of `seed` (the same
    /// trajectories every call), or with `cond.stochastic` from the
    /// continuing `rng` stream (a new sample each call).
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction> {
        let mut rng = prediction_stream(self.seed, self.rng, cond.stochastic);
        let out = self.sample(batch, Some(cond), &mut rng)?;
        if cond.stochastic {
            self.rng = rng;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::contact_logit;

    #[test]
    fn contact_logit_inverts_tanh_half() {
        for l in [-8.0f32, -1.5, 0.0, 0.3, 6.0] {
            let c = (l / 2.0).tanh();
            assert!((contact_logit(c) - l).abs() < 1e-3, "{l}");
        }
        assert!(contact_logit(3.0).is_finite() && contact_logit(-3.0) < -15.0);
    }
}
