//! Classifier-free guidance (Ho & Salimans 2022) as MDM trains it: each
//! sample's condition is replaced by the null (zero) condition with
//! probability p (MDM: 0.1), so one network learns both the conditional and
//! the unconditional x0. At sampling, x0 = uncond + s (cond - uncond), which
//! the fused sampler step computes (`ops::diffusion::sampler_step`); s = 1 is
//! the conditional model alone, s = 0 the unconditional one.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, Var};
use crate::nn::{DeviceRng, Mode};
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::gumbel::uniform;
use crate::runtime::{shape_err, Context, Result, Tensor};

/// MDM's condition-dropout probability.
pub const MDM_COND_DROP: f32 = 0.1;

/// Condition dropout with probability `p` per sample, in training only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CondDropout {
    /// The probability that a sample's condition is dropped.
    pub p: f32,
}

impl Default for CondDropout {
    fn default() -> Self {
        CondDropout { p: MDM_COND_DROP }
    }
}

impl CondDropout {
    /// The condition [B, ...] with each sample's row zeroed with probability
    /// p (drawn from `mode`'s stream); the identity outside training or at
    /// p = 0.
    pub fn apply(&self, cond: &Var, mode: &mut Mode) -> Result<Var> {
        if !mode.train || self.p == 0.0 {
            return Ok(cond.clone());
        }
        let batch = *cond
            .shape()
            .first()
            .ok_or_else(|| shape_err("CondDropout", "the condition must have a batch axis"))?;
        let keep = keep_mask(cond.value.ctx(), batch, self.p, &mut mode.rng)?;
        drop_condition(cond, &keep)
    }
}

/// A per-sample mask `[B]`: 1.0 (keep the condition) with probability 1 - p,
/// else 0.0, from the device RNG's uniforms.
pub fn keep_mask(ctx: &Arc<Context>, batch: usize, p: f32, rng: &mut DeviceRng) -> Result<Tensor> {
    if !(0.0..=1.0).contains(&p) {
        return Err(shape_err("keep_mask", format!("p = {p} must be in [0, 1]")));
    }
    let (seed, offset) = rng.take(batch);
    // u lies in (0, 1) strictly, so p = 0 keeps every sample and p = 1 none.
    ew::unary(&uniform(ctx, batch, seed, offset)?, Unary::GreaterThan(p))
}

/// cond [B, ...] times `keep` `[B]` per sample: dropped samples get the null
/// (zero) condition, and no gradient.
pub fn drop_condition(cond: &Var, keep: &Tensor) -> Result<Var> {
    let shape = cond.shape();
    if shape.is_empty() || keep.shape() != [shape[0]] {
        return Err(shape_err(
            "drop_condition",
            format!("keep {:?} must be [B] for cond {shape:?}", keep.shape()),
        ));
    }
    let mut per_sample = vec![1; shape.len()];
    per_sample[0] = shape[0];
    let keep = cond.tape().constant(keep.reshape(&per_sample)?);
    ag::mul(cond, &keep)
}
