//! HCTFormer, the transformer baseline: the official `FeedForward`
//! (`models/vq/encdec.py` of ap229997/latentact), layer for layer (SPEC §4).
//!
//! memory = `joint_mlp` (Linear(→D) ReLU Linear(D→D) ReLU Linear(D→D) ReLU)
//! over [video feature, text, contact-module features (heatmap 16, grid
//! 16)]; target = the learned `pos_enc` [T, D]; `transformer.layers.0..3`
//! (4 post-norm decoder layers, 4 heads, FFN 4D, dropout 0.2); `head`
//! D→128→70 and `contact_map.fc` D→D→D→778 (logits).
//!
//! Like the official data loader, every frame's memory token carries the
//! same clip features: the first frame's image in the forecast setting, the
//! sum of the first and the goal frame's features in the interpolation
//! setting, the text, and the first contact point's features. T identical
//! tokens are one token under attention, so the memory is [B, 1, D].
//! There is no raw contact point and no goal slot: nothing the LatentAct
//! route lacks.
//!
//! Where the small preset departs: FFN 4D is torch's default 2048 at the
//! paper's D = 512, and the ContactMap's hidden width 512 is D, so at
//! D = 512 the two coincide; at D = 128 they keep the width of InterPred's
//! heads. One model serves all four settings (see `inputs`).

use std::sync::Arc;

use crate::autograd::{reduce::reshape, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, HostRng, Mlp, Mode, ParamStore};
use crate::optim::AdamW;
use crate::runtime::{Context, Result};

use super::clip_encoder::check_batch;
use super::contact_module::{ContactModule, GridRange};
use super::decoder::{DecoderShape, QueryDecoder};
use super::inputs::{joint_features, joint_width, step_rng, Choices};
use super::losses::{read_terms, trajectory_losses, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::text_prior::{with_prior, TextPrior};
use super::{Conditioning, Predict, Prediction, Preset, StepReport, SteppedModel};

/// Decoder layers and heads of the official FeedForward.
pub const LAYERS: usize = 4;
pub const HEADS: usize = 4;

pub struct HctFormer {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    pub store: ParamStore,
    contact: ContactModule,
    joint_mlp: Mlp,
    transformer: QueryDecoder,
    head: Mlp,
    contact_map: Mlp,
    ctx: Arc<Context>,
}

impl HctFormer {
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        seed: u64,
    ) -> Result<HctFormer> {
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
        let joint_mlp = Mlp::new(
            ctx,
            s,
            rng,
            "joint_mlp",
            &[joint_width(&dims), d, d, d],
            true,
        )?;
        let shape = DecoderShape {
            layers: LAYERS,
            heads: HEADS,
            ffn: 4 * d,
            dropout: 0.2,
            init: preset.query_init,
        };
        let transformer = QueryDecoder::stack(
            ctx,
            s,
            rng,
            "pos_enc",
            "transformer.layers",
            preset.frames,
            d,
            shape,
        )?;
        let head = Mlp::new(ctx, s, rng, "head", &[d, 128, dims.pose], false)?;
        let contact_map = Mlp::new(
            ctx,
            s,
            rng,
            "contact_map.fc",
            &[d, d, d, dims.vertices],
            false,
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        TextPrior::register(ctx, s, dims.text, preset.frames * dims.pose)?;
        Ok(HctFormer {
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
            contact,
            joint_mlp,
            transformer,
            head,
            contact_map,
            ctx: ctx.clone(),
        })
    }

    /// [B, image + text + 32]: `inputs::joint_features`, the official
    /// `combined_feats` of one frame.
    pub fn joint_features(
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

    fn forward(
        &self,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
        mode: &mut Mode,
    ) -> Result<(Var, Var)> {
        check_batch("hctformer", batch, self.preset.frames, &self.dims)?;
        let memory = self
            .joint_mlp
            .forward(p, &self.joint_features(p, tape, batch, choices)?)?;
        let memory = reshape(&memory, &[batch.len(), 1, self.preset.d_model])?;
        let h = self.transformer.forward(p, &memory, mode)?;
        let out = (self.head.forward(p, &h)?, self.contact_map.forward(p, &h)?);
        with_prior(&self.store, tape, batch, out)
    }
}

impl SteppedModel for HctFormer {
    const NAME: &'static str = "hctformer";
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
        let norm = Normalizer::read(&self.store)?;
        let batch = &norm.batch(batch);
        let mut targets = Targets::standardized(&self.ctx, batch, &norm)?;
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (terms, total) = match train {
            Some((opt, lr, mode)) => {
                let mut host = step_rng(mode);
                let choices = Choices::train(batch.len(), &mut host, self.preset.trained_for);
                targets.sample_keypoint_frames(&mut host);
                let (traj, logits) = self.forward(&p, &tape, batch, &choices, mode)?;
                let terms = trajectory_losses(&traj, &logits, &targets, &self.weights)?;
                let total = terms.total()?;
                let grads = tape.backward(&total)?;
                opt.update(&p.grads_for_update(&grads), lr)?;
                (terms, total)
            }
            None => {
                let choices = Choices::validation(batch.len(), self.preset.trained_for);
                tape.no_grad(|| -> Result<_> {
                    let (traj, logits) =
                        self.forward(&p, &tape, batch, &choices, &mut Mode::eval())?;
                    let terms = trajectory_losses(&traj, &logits, &targets, &self.weights)?;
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

impl Predict for HctFormer {
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction> {
        let choices = Choices::fixed(batch.len(), cond);
        let norm = Normalizer::read(&self.store)?;
        let batch = &norm.batch(batch);
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let (traj, logits) =
            tape.no_grad(|| self.forward(&p, &tape, batch, &choices, &mut Mode::eval()))?;
        let mut trajectory = traj.value.to_vec()?;
        norm.trajectory_to_raw(&mut trajectory);
        Ok(Prediction {
            frames: batch.frames,
            trajectory,
            contact_logits: logits.value.to_vec()?,
        })
    }
}
