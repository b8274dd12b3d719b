//! The learned Indexer (SPEC §4, paper §3.2): test-time inputs → a
//! distribution over the codes of every quantizer at every frame.
//!
//! Input [text, image, goal (or the learned `goal_unknown`), contact-module
//! features of the first contact point (`contact_module`), the first contact
//! point itself] → `input_mlp` Linear(→2W) ReLU Linear(→W) ReLU as a
//! one-token memory (W = `preset.indexer_width`, 512 in the paper, whose
//! 1024 hidden width is 2W here); learned queries `decoder.queries` (T·Q,
//! W), q-major (query q·T + t is quantizer q at frame t), through one
//! decoder layer `decoder.layers.0` (1 head, dropout 0); `classifier`
//! W→2W→2W→K. Trained with cross-entropy against the codes the frozen
//! InterCode's encoder assigns (argmin, every quantizer). Prediction:
//! argmax, or a Gumbel sample at temperature 0.5.

use std::sync::Arc;

use crate::autograd::{loss, reduce::reshape, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, HostRng, Mlp, Mode, ParamStore};
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::gumbel::gumbel_max_sample;
use crate::ops::shape;
use crate::ops::vq::argmin_rows;
use crate::optim::AdamW;
use crate::runtime::{Context, Result, Tensor};

use super::clip_encoder::{check_batch, ClipEncoder};
use super::contact_module::GridRange;
use super::decoder::{QueryDecoder, QueryInit};
use super::inputs::{first_contact_points, step_rng, Choices};
use super::intercode::InterCode;
use super::normalizer::Normalizer;
use super::{Preset, StepReport, SteppedModel};

/// Gumbel temperature of stochastic code sampling.
pub const SAMPLE_TAU: f32 = 0.5;

/// The Indexer network and its parameters.
pub struct IndexerNet {
    pub preset: Preset,
    pub dims: FeatureDims,
    pub store: ParamStore,
    encoder: ClipEncoder,
    decoder: QueryDecoder,
    classifier: Mlp,
}

impl IndexerNet {
    pub fn new(
        ctx: &Arc<Context>,
        preset: &Preset,
        dims: FeatureDims,
        range: GridRange,
        seed: u64,
    ) -> Result<IndexerNet> {
        let w = preset.indexer_width;
        let mut store = ParamStore::new();
        let rng = &mut HostRng::new(seed);
        let s = &mut store;
        let mut encoder = ClipEncoder::new(
            ctx,
            s,
            rng,
            &dims,
            range,
            (preset.contact_unknown, preset.contact_volume),
            w,
        )?;
        encoder.goal_input = preset.goal_input;
        let queries = preset.frames * preset.quantizers;
        let decoder =
            QueryDecoder::new(ctx, s, rng, "decoder", queries, w, 0.0, QueryInit::Random)?;
        let classifier = Mlp::new(
            ctx,
            s,
            rng,
            "classifier",
            &[w, 2 * w, 2 * w, preset.codebook_size],
            false,
        )?;
        Normalizer::identity(&dims).register(ctx, s)?;
        Ok(IndexerNet {
            preset: preset.clone(),
            dims,
            store,
            encoder,
            decoder,
            classifier,
        })
    }

    fn check_batch(&self, batch: &ClipBatch) -> Result<()> {
        check_batch("indexer", batch, self.preset.frames, &self.dims)
    }

    /// Logits [B·Q·T, K] (rows in (b, q, t) order).
    pub fn logits(
        &self,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
        mode: &mut Mode,
    ) -> Result<Var> {
        self.check_batch(batch)?;
        let b = batch.len();
        let batch = &Normalizer::read(&self.store)?.batch(batch);
        let memory = self.encoder.forward(&self.store, p, tape, batch, choices)?;
        let h = self.decoder.forward(p, &memory, mode)?;
        let logits = self.classifier.forward(p, &h)?;
        let rows = b * self.preset.quantizers * self.preset.frames;
        reshape(&logits, &[rows, self.preset.codebook_size])
    }

    /// Predicted codes, one u32 tensor [B, T] per quantizer: argmax, or a
    /// Gumbel sample (temperature 0.5) with counters from `rng`.
    pub fn predict_codes(
        &self,
        batch: &ClipBatch,
        choices: &Choices,
        sample: Option<&mut crate::nn::DeviceRng>,
    ) -> Result<Vec<Tensor>> {
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let logits = tape.no_grad(|| self.logits(&p, &tape, batch, choices, &mut Mode::eval()))?;
        let idx = match sample {
            None => argmin_rows(&ew::unary(&logits.value, Unary::Neg)?)?,
            Some(rng) => {
                let (seed, offset) = rng.take(logits.value.numel());
                gumbel_max_sample(&logits.value, SAMPLE_TAU, seed, offset)?
            }
        };
        let (b, q, t) = (batch.len(), self.preset.quantizers, self.preset.frames);
        let idx = idx.reshape(&[b, q, t])?;
        (0..q)
            .map(|i| shape::slice(&idx, 1, i, i + 1)?.reshape(&[b, t]))
            .collect()
    }

    /// The expected codebook latent under the Indexer's distribution,
    /// Σ_q Σ_k p_q,t(k) · codebook_q(k), as `[B, T, D]`: the minimum-squared-
    /// error latent where argmax picks one mode of it.
    pub fn expected_latents(
        &self,
        batch: &ClipBatch,
        choices: &Choices,
        rvq: &super::rvq::ResidualVq,
        rvq_store: &ParamStore,
    ) -> Result<Tensor> {
        let tape = Tape::new();
        let p = self.store.bind(&tape);
        let logits = tape.no_grad(|| self.logits(&p, &tape, batch, choices, &mut Mode::eval()))?;
        let (b, q, t, k) = (
            batch.len(),
            self.preset.quantizers,
            self.preset.frames,
            self.preset.codebook_size,
        );
        let probs = crate::ops::softmax::softmax(&logits.value)?.reshape(&[b, q, t * k])?;
        let mut sum: Option<Tensor> = None;
        for i in 0..q {
            let p_i = shape::slice(&probs, 1, i, i + 1)?.reshape(&[b * t, k])?;
            let z = crate::ops::matmul::mm(&p_i, rvq.codebook(rvq_store, i)?)?;
            sum = Some(match sum {
                None => z,
                Some(s) => ew::add(&s, &z)?,
            });
        }
        sum.expect("Q >= 1").reshape(&[b, t, self.preset.d_model])
    }
}

/// The Indexer's training stage: the network plus the frozen InterCode
/// whose encoder gives the targets (kept in its own, all-frozen store: the
/// Indexer's checkpoint holds the Indexer alone).
pub struct IndexerStage {
    pub net: IndexerNet,
    pub intercode: InterCode,
}

impl IndexerStage {
    /// The official `rel_mask` over the [B·Q·T] cross-entropy rows: a clip
    /// counts where its contact point is known (`first_contact_points`).
    /// OUR CHOICE: the masked mean (divided by the rows kept), where the
    /// official `torch.mean(loss * mask)` divides by all rows.
    fn rel_mask(&self, ctx: &Arc<Context>, batch: &ClipBatch) -> Result<Tensor> {
        let (_, known) = first_contact_points(batch);
        let rows = self.net.preset.quantizers * batch.frames;
        let mask: Vec<f32> = known
            .iter()
            .flat_map(|&k| std::iter::repeat_n(k as u8 as f32, rows))
            .collect();
        Tensor::from_slice(ctx, &mask, &[mask.len()])
    }

    /// Target codes [B·Q·T] in (b, q, t) order.
    fn targets(&mut self, batch: &ClipBatch) -> Result<Tensor> {
        let codes = self.intercode.encoder_codes(batch)?;
        let (b, t) = (batch.len(), batch.frames);
        let per_layer: Vec<Tensor> = codes
            .iter()
            .map(|c| c.reshape(&[b, 1, t]))
            .collect::<Result<_>>()?;
        let refs: Vec<&Tensor> = per_layer.iter().collect();
        shape::concat(&refs, 1)?.reshape(&[b * codes.len() * t])
    }
}

impl SteppedModel for IndexerStage {
    const NAME: &'static str = "indexer";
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
        self.net.check_batch(batch)?;
        let labels = self.targets(batch)?;
        let mask = self.rel_mask(labels.ctx(), batch)?;
        let tape = Tape::new();
        let p = self.net.store.bind(&tape);
        let report = |ce: &Var| -> Result<StepReport> {
            let v = ce.value.to_vec()?[0];
            Ok(StepReport {
                total: v,
                terms: vec![("index_ce".into(), v)],
                codebook: Vec::new(),
            })
        };
        match train {
            Some((opt, lr, mode)) => {
                let choices = Choices::train(
                    batch.len(),
                    &mut step_rng(mode),
                    self.net.preset.trained_for,
                );
                let logits = self.net.logits(&p, &tape, batch, &choices, mode)?;
                let ce = loss::cross_entropy(&logits, &labels, Some(&mask))?;
                let grads = tape.backward(&ce)?;
                opt.update(&p.grads_for_update(&grads), lr)?;
                report(&ce)
            }
            None => {
                let choices = Choices::validation(batch.len(), self.net.preset.trained_for);
                let ce = tape.no_grad(|| -> Result<Var> {
                    let logits = self
                        .net
                        .logits(&p, &tape, batch, &choices, &mut Mode::eval())?;
                    loss::cross_entropy(&logits, &labels, Some(&mask))
                })?;
                report(&ce)
            }
        }
    }
}
