//! HCTFormer, the transformer baseline (SPEC §4): the same conditioning
//! features as the Indexer ([text, image, goal or the learned
//! `goal_unknown`, contact-module features of the first contact point, the
//! point]) → `input_mlp` Linear(→2D) ReLU Linear(→D) ReLU as a one-token
//! memory → one decoder layer `decoder.layers.0` (1 head, FFN 4D, dropout
//! 0.2) over learned trajectory queries `decoder.queries` (T, D) → the
//! InterCode heads `pose_head`, `contact_head`. One training stage, no
//! codebook; the trajectory losses of InterCode without the commitment.

use std::sync::Arc;

use crate::autograd::{Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, HostRng, Mode, ParamStore};
use crate::optim::AdamW;
use crate::runtime::{Context, Result};

use super::clip_encoder::{check_batch, ClipEncoder};
use super::contact_module::GridRange;
use super::decoder::{QueryDecoder, TrajectoryHeads};
use super::inputs::{step_rng, Choices};
use super::losses::{read_terms, trajectory_losses, LossWeights, Targets};
use super::normalizer::Normalizer;
use super::{Conditioning, Predict, Prediction, Preset, StepReport, SteppedModel};

pub struct HctFormer {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub weights: LossWeights,
    pub store: ParamStore,
    encoder: ClipEncoder,
    decoder: QueryDecoder,
    heads: TrajectoryHeads,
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
        let encoder = ClipEncoder::new(ctx, s, rng, &dims, range, d)?;
        let decoder = QueryDecoder::new(ctx, s, rng, "decoder", preset.frames, d, 0.2)?;
        let heads = TrajectoryHeads::new(ctx, s, rng, "", d, dims.pose, dims.vertices)?;
        Normalizer::identity(&dims).register(ctx, s)?;
        Ok(HctFormer {
            preset: preset.clone(),
            dims,
            weights: LossWeights::default(),
            store,
            encoder,
            decoder,
            heads,
            ctx: ctx.clone(),
        })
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
        let memory = self.encoder.forward(&self.store, p, tape, batch, choices)?;
        let h = self.decoder.forward(p, &memory, mode)?;
        self.heads.forward(p, &h)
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
                let choices = Choices::draw(batch.len(), &mut host);
                targets.sample_keypoint_frames(&mut host);
                let (traj, logits) = self.forward(&p, &tape, batch, &choices, mode)?;
                let terms = trajectory_losses(&traj, &logits, &targets, &self.weights)?;
                let total = terms.total()?;
                let grads = tape.backward(&total)?;
                opt.update(&p.grads_for_update(&grads), lr)?;
                (terms, total)
            }
            None => {
                let choices = Choices::eval_default(batch.len());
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
