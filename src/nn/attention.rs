//! torch.nn.MultiheadAttention (batch_first) on the fused attention kernel:
//! `in_proj_weight` `[3D, D]` and `in_proj_bias` `[3D]` hold the q, k, v
//! projections stacked, `out_proj.weight` / `out_proj.bias` the output.

use std::sync::Arc;

use crate::autograd::{
    attention::attention_var, matmul::matmul_var, reduce::reshape, shape::permute, shape::slice,
    Var,
};
use crate::nn::{init, Bound, HostRng, ParamStore};
use crate::ops::matmul::Activation;
use crate::runtime::{shape_err, Context, Result, Tensor};

/// torch.nn.MultiheadAttention (batch first, no masks): `{name}.in_proj_weight` [3E, E], `{name}.in_proj_bias`, `{name}.out_proj.*`.
#[derive(Clone, Debug)]
pub struct MultiheadAttention {
    /// The parameter-name prefix.
    pub name: String,
    /// The model width E.
    pub embed_dim: usize,
    /// The number of heads; E must divide by it.
    pub heads: usize,
}

impl MultiheadAttention {
    /// PyTorch's init: xavier-uniform in_proj, zero biases, default out_proj weight.
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        embed_dim: usize,
        heads: usize,
    ) -> Result<Self> {
        if heads == 0 || !embed_dim.is_multiple_of(heads) {
            return Err(shape_err(
                "MultiheadAttention",
                format!("embed_dim {embed_dim} is not divisible by {heads} heads"),
            ));
        }
        let d = embed_dim;
        store.add_host(
            ctx,
            &format!("{name}.in_proj_weight"),
            &init::xavier_uniform(rng, d, 3 * d),
            &[3 * d, d],
        )?;
        store.add_host(
            ctx,
            &format!("{name}.in_proj_bias"),
            &vec![0.0; 3 * d],
            &[3 * d],
        )?;
        store.add_host(
            ctx,
            &format!("{name}.out_proj.weight"),
            &init::pytorch_default(rng, d * d, d),
            &[d, d],
        )?;
        store.add_host(ctx, &format!("{name}.out_proj.bias"), &vec![0.0; d], &[d])?;
        Ok(MultiheadAttention {
            name: name.to_string(),
            embed_dim,
            heads,
        })
    }

    fn param<'a>(&self, p: &'a Bound, what: &str) -> Result<&'a Var> {
        p.get(&format!("{}.{what}", self.name))
    }

    /// [B, T, D] -> [B, H, T, D/H] (a view when H = 1).
    fn split_heads(&self, x: &Var) -> Result<Var> {
        let (b, t, d) = (x.shape()[0], x.shape()[1], self.embed_dim);
        let h = self.heads;
        let x = reshape(x, &[b, t, h, d / h])?;
        if h == 1 {
            reshape(&x, &[b, 1, t, d])
        } else {
            permute(&x, &[0, 2, 1, 3])
        }
    }

    fn merge_heads(&self, x: &Var) -> Result<Var> {
        let (b, h, t, dh) = (x.shape()[0], x.shape()[1], x.shape()[2], x.shape()[3]);
        let x = if h == 1 {
            x.clone()
        } else {
            permute(x, &[0, 2, 1, 3])?
        };
        reshape(&x, &[b, t, h * dh])
    }

    /// query [B, Tq, D], key/value [B, Tk, D]; `mask` additive [Tq, Tk].
    pub fn forward(
        &self,
        p: &Bound,
        query: &Var,
        key: &Var,
        value: &Var,
        mask: Option<&Tensor>,
    ) -> Result<Var> {
        let d = self.embed_dim;
        for (arg, x) in [("query", query), ("key", key), ("value", value)] {
            if x.value.rank() != 3 || x.shape()[2] != d {
                return Err(shape_err(
                    &self.name,
                    format!("{arg} {:?} must be [B, T, {d}]", x.shape()),
                ));
            }
        }
        let w = self.param(p, "in_proj_weight")?;
        let bias = self.param(p, "in_proj_bias")?;
        let proj = |x: &Var, part: usize| -> Result<Var> {
            let wp = slice(w, 0, part * d, (part + 1) * d)?;
            let bp = slice(bias, 0, part * d, (part + 1) * d)?;
            matmul_var(x, &wp, Some(&bp), false, true, Activation::None)
        };
        // Three projections by slices of the stacked weight rather than one
        // [3D] projection sliced afterwards: slicing the [D, D] weights is a
        // contiguous copy, while slicing [B, T, 3D] activations (and padding
        // their gradients back with zeros) was 12% of a training step.
        let (q, k, v) = (proj(query, 0)?, proj(key, 1)?, proj(value, 2)?);
        let attended = attention_var(
            &self.split_heads(&q)?,
            &self.split_heads(&k)?,
            &self.split_heads(&v)?,
            mask,
            None,
        )?;
        let merged = self.merge_heads(&attended)?;
        matmul_var(
            &merged,
            self.param(p, "out_proj.weight")?,
            Some(self.param(p, "out_proj.bias")?),
            false,
            true,
            Activation::None,
        )
    }
}
