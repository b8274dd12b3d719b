//! MDM's TimestepEmbedder: the sinusoidal encoding of the timestep (the
//! transformer's positional encoding, Vaswani et al. 2017) followed by
//! Linear - SiLU - Linear.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, shape::embedding, Var};
use crate::nn::{Bound, HostRng, Linear, ParamStore};
use crate::ops::elementwise::Unary;
use crate::runtime::{shape_err, Context, Result, Tensor};

/// The encoding table [steps, dim]: pe[t, 2i] = sin(t ω_i), pe[t, 2i + 1] =
/// cos(t ω_i), ω_i = 10000^(-2i/dim) (computed in f64). `dim` must be even.
pub fn sinusoidal_table(steps: usize, dim: usize) -> Vec<f32> {
    let mut pe = vec![0f32; steps * dim];
    for t in 0..steps {
        for i in 0..dim / 2 {
            let w = (-((2 * i) as f64) * 10000f64.ln() / dim as f64).exp();
            let a = t as f64 * w;
            pe[t * dim + 2 * i] = a.sin() as f32;
            pe[t * dim + 2 * i + 1] = a.cos() as f32;
        }
    }
    pe
}

/// `emb(t) = W2 silu(W1 pe[t] + b1) + b2`, both layers `dim` wide, named
/// `{name}.time_embed.0` and `{name}.time_embed.2` (MDM's nn.Sequential).
#[derive(Clone, Debug)]
pub struct TimestepEmbedder {
    /// The encoding table [steps, dim] (a constant, not a parameter).
    pub table: Tensor,
    /// The first Linear.
    pub lin1: Linear,
    /// The second Linear.
    pub lin2: Linear,
}

impl TimestepEmbedder {
    /// Registers the two Linear layers (PyTorch's default init) for
    /// timesteps 0..steps.
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        dim: usize,
        steps: usize,
    ) -> Result<TimestepEmbedder> {
        if dim == 0 || !dim.is_multiple_of(2) || steps == 0 {
            return Err(shape_err(
                "TimestepEmbedder",
                format!("dim {dim} must be even and positive, steps {steps} positive"),
            ));
        }
        let table = Tensor::from_slice(ctx, &sinusoidal_table(steps, dim), &[steps, dim])?;
        let lin1 = Linear::new(
            ctx,
            store,
            rng,
            &format!("{name}.time_embed.0"),
            dim,
            dim,
            true,
        )?;
        let lin2 = Linear::new(
            ctx,
            store,
            rng,
            &format!("{name}.time_embed.2"),
            dim,
            dim,
            true,
        )?;
        Ok(TimestepEmbedder { table, lin1, lin2 })
    }

    /// The embeddings [B, dim] of timesteps `t` (`u32 [B]`).
    pub fn forward(&self, p: &Bound, t: &Tensor) -> Result<Var> {
        let w = p.get(&format!("{}.weight", self.lin1.name))?;
        let pe = embedding(&w.tape().constant(self.table.clone()), t)?;
        let h = ag::unary(&self.lin1.forward(p, &pe)?, Unary::Silu)?;
        self.lin2.forward(p, &h)
    }
}
