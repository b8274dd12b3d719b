//! Linear, LayerNorm and MLP layers with PyTorch semantics and names.

use std::sync::Arc;

use crate::autograd::{layernorm::layer_norm_var, matmul::matmul_var, Var};
use crate::nn::{init, Bound, HostRng, ParamStore};
use crate::ops::matmul::Activation;
use crate::runtime::{Context, Result};

/// y = act(x Wᵀ + b), weight `[out, in]` and bias `[out]` as torch.nn.Linear.
#[derive(Clone, Debug)]
pub struct Linear {
    /// The parameter-name prefix: `{name}.weight`, `{name}.bias`.
    pub name: String,
    /// Input width.
    pub in_features: usize,
    /// Output width.
    pub out_features: usize,
    /// Whether there is a bias.
    pub bias: bool,
}

impl Linear {
    /// Registers `{name}.weight` and `{name}.bias` with PyTorch's default init.
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        in_f: usize,
        out_f: usize,
        bias: bool,
    ) -> Result<Linear> {
        store.add_host(
            ctx,
            &format!("{name}.weight"),
            &init::pytorch_default(rng, out_f * in_f, in_f),
            &[out_f, in_f],
        )?;
        if bias {
            store.add_host(
                ctx,
                &format!("{name}.bias"),
                &init::pytorch_default(rng, out_f, in_f),
                &[out_f],
            )?;
        }
        Ok(Linear {
            name: name.to_string(),
            in_features: in_f,
            out_features: out_f,
            bias,
        })
    }

    /// x Wᵀ + b over the last axis of x.
    pub fn forward(&self, p: &Bound, x: &Var) -> Result<Var> {
        self.forward_act(p, x, Activation::None)
    }

    /// With the activation fused into the matmul epilogue.
    pub fn forward_act(&self, p: &Bound, x: &Var, act: Activation) -> Result<Var> {
        let w = p.get(&format!("{}.weight", self.name))?;
        let b = if self.bias {
            Some(p.get(&format!("{}.bias", self.name))?)
        } else {
            None
        };
        matmul_var(x, w, b, false, true, act)
    }
}

/// torch.nn.LayerNorm over the last axis, `{name}.weight` = 1, `{name}.bias` = 0.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    /// The parameter-name prefix.
    pub name: String,
    /// Added to the variance (1e-5, PyTorch's default).
    pub eps: f32,
}

impl LayerNorm {
    /// Registers a layer norm over the last `dim` features.
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        name: &str,
        dim: usize,
    ) -> Result<LayerNorm> {
        store.add_host(ctx, &format!("{name}.weight"), &vec![1.0; dim], &[dim])?;
        store.add_host(ctx, &format!("{name}.bias"), &vec![0.0; dim], &[dim])?;
        Ok(LayerNorm {
            name: name.to_string(),
            eps: 1e-5,
        })
    }

    /// The normalised, scaled and shifted x.
    pub fn forward(&self, p: &Bound, x: &Var) -> Result<Var> {
        let w = p.get(&format!("{}.weight", self.name))?;
        let b = p.get(&format!("{}.bias", self.name))?;
        layer_norm_var(x, Some(w), Some(b), self.eps)
    }
}

/// A stack of Linear layers with ReLU between them (none after the last),
/// named `{name}.0`, `{name}.2`, ... as an nn.Sequential of Linear/ReLU.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The Linear layers, in order.
    pub layers: Vec<Linear>,
    /// Apply ReLU after the last layer too.
    pub final_relu: bool,
}

impl Mlp {
    /// Layers of widths `dims[0] → dims[1] → …`, PyTorch's default init.
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        dims: &[usize],
        final_relu: bool,
    ) -> Result<Mlp> {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                Linear::new(
                    ctx,
                    store,
                    rng,
                    &format!("{name}.{}", 2 * i),
                    w[0],
                    w[1],
                    true,
                )
            })
            .collect::<Result<_>>()?;
        Ok(Mlp { layers, final_relu })
    }

    /// Runs the stack on x.
    pub fn forward(&self, p: &Bound, x: &Var) -> Result<Var> {
        let mut h = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            let last = i + 1 == self.layers.len();
            let act = if !last || self.final_relu {
                Activation::Relu
            } else {
                Activation::None
            };
            h = layer.forward_act(p, &h, act)?;
        }
        Ok(h)
    }
}
