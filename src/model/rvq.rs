//! InterCode's residual vector quantiser (SPEC §4; the official
//! `ResidualVQ` over `QuantizeEMAReset` layers), wired from the tested ops:
//! `ops::vq` (distances, argmin), `ops::gumbel` (Gumbel-max sampling),
//! `ops::vq_ema` (initialisation from the first batch, EMA update with
//! dead-code reset, quantize-dropout cutoff) and `autograd::vq`
//! (straight-through estimator).
//!
//! State, all frozen tensors in the owner's ParamStore under `{p}` =
//! the quantiser's prefix: `{p}.layers.{i}.codebook` [K, D],
//! `{p}.layers.{i}.code_sum` `[K, D]`, `{p}.layers.{i}.code_count` `[K]` and
//! `{p}.layers.{i}.initialised` `[1]` (0 until the layer's first training
//! batch has initialised its codebook).
//!
//! Training, per batch: a cutoff c (quantize dropout p = 0.2: with
//! probability p only layers 0..c run, c uniform in 1..=Q); for each layer
//! that runs, on its input r (the residual): initialise the codebook from r
//! if the layer never was; index = argmax(−dist/τ + Gumbel), τ = 0.5
//! (dist the squared Euclidean distance; τ = 0 takes the argmin);
//! x_q = `codebook[index]` (the codebook before this batch's update);
//! output r + (x_q − r).detach(); commitment MSE(r, x_q.detach()); then the
//! EMA update (decay 0.99) and dead-code reset; the next residual is
//! r − x_q.detach(). Evaluation: argmin, every layer, no update.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, loss, vq::straight_through, Tape, Var};
use crate::nn::{HostRng, Mode, ParamStore};
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::gumbel::gumbel_max_sample;
use crate::ops::shape::embedding;
use crate::ops::vq::{vq_distances, vq_nearest};
use crate::ops::vq_ema::{
    ema_update, init_codebook, quantize_dropout_cutoff, DeadCodeReset, EmaCodebook,
    DEFAULT_DEAD_THRESHOLD, DEFAULT_DECAY,
};
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::CodebookStats;

/// Gumbel temperature of the training-time code choice.
pub const TRAIN_TAU: f32 = 0.5;
/// Probability that a training batch runs only the first c quantizers.
pub const QUANTIZE_DROPOUT: f64 = 0.2;

#[derive(Clone, Debug)]
pub struct ResidualVq {
    pub prefix: String,
    pub quantizers: usize,
    pub codes: usize,
    pub dim: usize,
    /// EMA decay (0.99) and quantize-dropout probability (0.2); fields so
    /// tests can isolate the initialisation (decay 1) or force dropout.
    pub decay: f32,
    pub dropout_p: f64,
    /// Gumbel temperature of the training-time code choice (0.5, the
    /// official `sample_codebook_temp`); 0 picks the nearest code (argmin)
    /// in training too, as the official `gumbel_sample` does for
    /// temperature 0.
    pub tau: f32,
    /// Which batch rows dead codes are reset to (ours by default; the
    /// official first K rows with `DeadCodeReset::FirstRows`).
    pub dead_code_reset: DeadCodeReset,
    /// Host cache of the `initialised` flags once they are known to be 1
    /// (the device flag is read only while a layer is not known to be).
    known_initialised: Vec<bool>,
}

/// What a forward pass gives.
pub struct RvqOutput {
    /// [N, D], the sum of the layers' (straight-through) outputs.
    pub quantized: Var,
    /// `[1]`, commitment loss averaged over the layers that ran.
    pub commit: Var,
    /// Code indices `[N]` (u32) of each layer that ran.
    pub indices: Vec<Tensor>,
    /// Per layer that ran, how many rows picked each code (u32 `[K]`; training only).
    pub batch_counts: Vec<Tensor>,
}

impl ResidualVq {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        prefix: &str,
        quantizers: usize,
        codes: usize,
        dim: usize,
    ) -> Result<ResidualVq> {
        if quantizers == 0 || codes == 0 || dim == 0 {
            return Err(shape_err(
                prefix,
                format!("residual VQ needs Q, K, D >= 1 (got {quantizers}, {codes}, {dim})"),
            ));
        }
        let rvq = ResidualVq {
            prefix: prefix.to_string(),
            quantizers,
            codes,
            dim,
            decay: DEFAULT_DECAY,
            dropout_p: QUANTIZE_DROPOUT,
            tau: TRAIN_TAU,
            dead_code_reset: DeadCodeReset::default(),
            known_initialised: vec![false; quantizers],
        };
        for i in 0..quantizers {
            // Placeholder values until the first batch initialises the layer
            // (the `initialised` flag says which); zeros are never used.
            for (name, t) in [
                ("codebook", Tensor::zeros(ctx, &[codes, dim])),
                ("code_sum", Tensor::zeros(ctx, &[codes, dim])),
                ("code_count", Tensor::zeros(ctx, &[codes])),
                ("initialised", Tensor::zeros(ctx, &[1])),
            ] {
                let full = rvq.name(i, name);
                store.add(&full, t)?;
                store.frozen.insert(full);
            }
        }
        Ok(rvq)
    }

    pub fn name(&self, layer: usize, what: &str) -> String {
        format!("{}.layers.{layer}.{what}", self.prefix)
    }

    pub fn codebook<'a>(&self, store: &'a ParamStore, layer: usize) -> Result<&'a Tensor> {
        store.get(&self.name(layer, "codebook"))
    }

    fn state(&self, store: &ParamStore, layer: usize) -> Result<EmaCodebook> {
        Ok(EmaCodebook {
            codebook: store.get(&self.name(layer, "codebook"))?.clone(),
            code_sum: store.get(&self.name(layer, "code_sum"))?.clone(),
            code_count: store.get(&self.name(layer, "code_count"))?.clone(),
        })
    }

    fn put_state(&self, store: &mut ParamStore, layer: usize, s: EmaCodebook) {
        store
            .tensors
            .insert(self.name(layer, "codebook"), s.codebook);
        store
            .tensors
            .insert(self.name(layer, "code_sum"), s.code_sum);
        store
            .tensors
            .insert(self.name(layer, "code_count"), s.code_count);
    }

    /// Whether layer `i` has been initialised (reads the device flag until
    /// it is known to be set).
    pub fn is_initialised(&mut self, store: &ParamStore, i: usize) -> Result<bool> {
        if !self.known_initialised[i] {
            self.known_initialised[i] = store.read(&self.name(i, "initialised"))?[0] > 0.5;
        }
        Ok(self.known_initialised[i])
    }

    /// Errors naming the first layer that was never initialised (a frozen
    /// InterCode must have been trained).
    pub fn check_initialised(&mut self, store: &ParamStore) -> Result<()> {
        for i in 0..self.quantizers {
            if !self.is_initialised(store, i)? {
                return Err(shape_err(
                    self.name(i, "initialised"),
                    "this codebook layer was never initialised by a training batch \
                     (is the InterCode checkpoint trained?)",
                ));
            }
        }
        Ok(())
    }

    fn check_input(&self, x: &[usize]) -> Result<()> {
        if x.len() != 2 || x[1] != self.dim || x[0] == 0 {
            return Err(shape_err(
                &self.prefix,
                format!("input {x:?} must be [N, {}] with N >= 1", self.dim),
            ));
        }
        Ok(())
    }

    /// Training forward on x [N, D] with the EMA update of every layer that
    /// runs (the store's codebook tensors are replaced by the updated ones).
    pub fn forward_train(
        &mut self,
        store: &mut ParamStore,
        x: &Var,
        mode: &mut Mode,
        host_rng: &mut HostRng,
    ) -> Result<RvqOutput> {
        self.check_input(x.shape())?;
        let tape = x.tape().clone();
        let n = x.shape()[0];
        let cutoff = quantize_dropout_cutoff(host_rng, self.quantizers, self.dropout_p);
        let mut residual = x.clone();
        let mut quantized: Option<Var> = None;
        let mut commit: Option<Var> = None;
        let (mut indices, mut batch_counts) = (Vec::new(), Vec::new());
        for i in 0..cutoff {
            if !self.is_initialised(store, i)? {
                let (seed, offset) = mode.rng.take(2 * self.codes * self.dim);
                let s = init_codebook(&residual.value, self.codes, seed, offset)?;
                self.put_state(store, i, s);
                store.get(&self.name(i, "initialised"))?.write(&[1.0])?;
                self.known_initialised[i] = true;
            }
            let state = self.state(store, i)?;
            // Counters are taken whatever tau is, so the stream does not
            // depend on it.
            let (seed, offset) = mode.rng.take(n * self.codes);
            let idx = if self.tau > 0.0 {
                let neg = ew::unary(&vq_distances(&residual.value, &state.codebook)?, Unary::Neg)?;
                gumbel_max_sample(&neg, self.tau, seed, offset)?
            } else {
                vq_nearest(&residual.value, &state.codebook)?
            };
            let x_q = embedding(&state.codebook, &idx)?;
            let out = straight_through(&residual, &x_q)?;
            let c = loss::mse(&residual, &x_q)?;
            // The official reset's tile noise (N < K) reads counters
            // offset .. offset + 2 K D; ours reads offset .. offset + K.
            let counters = match self.dead_code_reset {
                DeadCodeReset::Random => self.codes,
                DeadCodeReset::FirstRows => 2 * self.codes * self.dim,
            };
            let (seed, offset) = mode.rng.take(counters);
            let upd = ema_update(
                &state,
                &residual.value,
                &idx,
                self.decay,
                DEFAULT_DEAD_THRESHOLD,
                self.dead_code_reset,
                seed,
                offset,
            )?;
            self.put_state(store, i, upd.state);
            batch_counts.push(upd.batch_counts);
            indices.push(idx);
            residual = ag::sub(&residual, &tape.constant(x_q))?;
            quantized = Some(match quantized {
                None => out,
                Some(q) => ag::add(&q, &out)?,
            });
            commit = Some(match commit {
                None => c,
                Some(s) => ag::add(&s, &c)?,
            });
        }
        Ok(RvqOutput {
            quantized: quantized.expect("cutoff >= 1"),
            commit: ag::scale(&commit.expect("cutoff >= 1"), 1.0 / cutoff as f32)?,
            indices,
            batch_counts,
        })
    }

    /// Evaluation forward: argmin codes, every layer, no state change.
    pub fn forward_eval(&mut self, store: &ParamStore, x: &Var) -> Result<RvqOutput> {
        self.check_input(x.shape())?;
        self.check_initialised(store)?;
        let tape = x.tape().clone();
        let mut residual = x.clone();
        let mut quantized: Option<Var> = None;
        let mut commit: Option<Var> = None;
        let mut indices = Vec::new();
        for i in 0..self.quantizers {
            let codebook = self.codebook(store, i)?;
            let idx = vq_nearest(&residual.value, codebook)?;
            let x_q = embedding(codebook, &idx)?;
            let out = straight_through(&residual, &x_q)?;
            let c = loss::mse(&residual, &x_q)?;
            indices.push(idx);
            residual = ag::sub(&residual, &tape.constant(x_q))?;
            quantized = Some(match quantized {
                None => out,
                Some(q) => ag::add(&q, &out)?,
            });
            commit = Some(match commit {
                None => c,
                Some(s) => ag::add(&s, &c)?,
            });
        }
        Ok(RvqOutput {
            quantized: quantized.expect("Q >= 1"),
            commit: ag::scale(&commit.expect("Q >= 1"), 1.0 / self.quantizers as f32)?,
            indices,
            batch_counts: Vec::new(),
        })
    }

    /// The argmin code of every layer for x [N, D] (a tensor: no tape).
    pub fn encode(&mut self, store: &ParamStore, x: &Tensor) -> Result<Vec<Tensor>> {
        let tape = Tape::new();
        let out = tape.no_grad(|| self.forward_eval(store, &tape.constant(x.clone())))?;
        Ok(out.indices)
    }

    /// Σ_q `codebook_q[indices_q]`: indices one u32 tensor per layer, any
    /// (equal) shape S; the result is S ++ `[D]`.
    pub fn decode(&self, store: &ParamStore, indices: &[Tensor]) -> Result<Tensor> {
        if indices.len() != self.quantizers {
            return Err(shape_err(
                &self.prefix,
                format!(
                    "{} index tensors for {} quantizers",
                    indices.len(),
                    self.quantizers
                ),
            ));
        }
        let mut sum: Option<Tensor> = None;
        for (i, idx) in indices.iter().enumerate() {
            let rows = embedding(self.codebook(store, i)?, idx)?;
            sum = Some(match sum {
                None => rows,
                Some(s) => ew::add(&s, &rows)?,
            });
        }
        Ok(sum.expect("Q >= 1"))
    }
}

/// Usage and perplexity of one layer from its code counts.
pub fn codebook_stats(counts: &[u32]) -> CodebookStats {
    let total: u64 = counts.iter().map(|&c| c as u64).sum();
    if counts.is_empty() || total == 0 {
        return CodebookStats::default();
    }
    let used = counts.iter().filter(|&&c| c > 0).count();
    let entropy: f64 = counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / total as f64;
            -p * p.ln()
        })
        .sum();
    CodebookStats {
        usage: used as f32 / counts.len() as f32,
        perplexity: entropy.exp() as f32,
    }
}

/// One entry per quantizer from the counts of the layers that ran (the
/// first `counts.len()`); layers skipped by quantize dropout report zeros.
pub fn layer_stats(counts: &[Tensor], quantizers: usize) -> Result<Vec<CodebookStats>> {
    let mut stats = Vec::with_capacity(quantizers);
    if !counts.is_empty() {
        let refs: Vec<&Tensor> = counts.iter().collect();
        let all = crate::ops::shape::concat(&refs, 0)?.to_vec_u32()?;
        let k = all.len() / counts.len();
        stats.extend(all.chunks_exact(k).map(codebook_stats));
    }
    stats.resize(quantizers, CodebookStats::default());
    Ok(stats)
}
