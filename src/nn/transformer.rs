//! Post-norm transformer layers as torch.nn.TransformerEncoderLayer /
//! TransformerDecoderLayer (batch_first, norm_first = False), with PyTorch's
//! parameter names; ReLU (PyTorch's default) or exact GELU (MDM's encoder)
//! in the feed-forward block.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, elementwise::add, Var};
use crate::nn::dropout::{dropout, Mode};
use crate::nn::{Bound, HostRng, LayerNorm, Linear, MultiheadAttention, ParamStore};
use crate::ops::elementwise::Unary;
use crate::ops::matmul::Activation;
use crate::runtime::{Context, Result, Tensor};

/// The feed-forward block's activation (torch's `activation` argument).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FfnActivation {
    /// max(x, 0), PyTorch's default.
    #[default]
    Relu,
    /// Exact GELU, x Φ(x) (torch's `activation="gelu"`, which MDM uses).
    Gelu,
}

/// The transformer layers' feed-forward block: linear2(dropout(act(linear1(x)))).
#[derive(Clone, Debug)]
pub struct FeedForward {
    /// d → ffn.
    pub linear1: Linear,
    /// ffn → d.
    pub linear2: Linear,
    /// Dropout probability after the activation.
    pub dropout: f32,
    /// The activation after linear1.
    pub activation: FfnActivation,
}

impl FeedForward {
    fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        d: usize,
        ffn: usize,
        dropout: f32,
    ) -> Result<Self> {
        Ok(FeedForward {
            linear1: Linear::new(ctx, store, rng, &format!("{name}.linear1"), d, ffn, true)?,
            linear2: Linear::new(ctx, store, rng, &format!("{name}.linear2"), ffn, d, true)?,
            dropout,
            activation: FfnActivation::Relu,
        })
    }

    /// linear2(dropout(act(linear1(x)))), ReLU fused into the first matmul
    /// (the matmul epilogue's GELU is the tanh approximation, so the exact
    /// one is a separate op).
    fn forward(&self, p: &Bound, x: &Var, mode: &mut Mode) -> Result<Var> {
        let h = match self.activation {
            FfnActivation::Relu => self.linear1.forward_act(p, x, Activation::Relu)?,
            FfnActivation::Gelu => ag::unary(&self.linear1.forward(p, x)?, Unary::GeluErf)?,
        };
        let h = dropout(&h, self.dropout, mode)?;
        self.linear2.forward(p, &h)
    }
}

/// torch.nn.TransformerEncoderLayer, post-norm, batch first (ReLU unless
/// `with_activation` says otherwise).
#[derive(Clone, Debug)]
pub struct TransformerEncoderLayer {
    /// Self-attention over the tokens.
    pub self_attn: MultiheadAttention,
    /// The feed-forward block.
    pub ff: FeedForward,
    /// The norm after the attention's residual.
    pub norm1: LayerNorm,
    /// The norm after the feed-forward's residual.
    pub norm2: LayerNorm,
    /// Dropout probability on each residual branch.
    pub dropout: f32,
}

impl TransformerEncoderLayer {
    /// Registers `{name}.self_attn.*`, `{name}.linear1/2.*` and `{name}.norm1/2.*` for width `d`, `heads` heads and feed-forward width `ffn`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        d: usize,
        heads: usize,
        ffn: usize,
        dropout: f32,
    ) -> Result<Self> {
        Ok(TransformerEncoderLayer {
            self_attn: MultiheadAttention::new(
                ctx,
                store,
                rng,
                &format!("{name}.self_attn"),
                d,
                heads,
            )?,
            ff: FeedForward::new(ctx, store, rng, name, d, ffn, dropout)?,
            norm1: LayerNorm::new(ctx, store, &format!("{name}.norm1"), d)?,
            norm2: LayerNorm::new(ctx, store, &format!("{name}.norm2"), d)?,
            dropout,
        })
    }

    /// The layer with `activation` in its feed-forward block.
    pub fn with_activation(mut self, activation: FfnActivation) -> Self {
        self.ff.activation = activation;
        self
    }

    /// x [B, T, D]; `mask` additive [T, T].
    pub fn forward(
        &self,
        p: &Bound,
        x: &Var,
        mask: Option<&Tensor>,
        mode: &mut Mode,
    ) -> Result<Var> {
        let sa = self.self_attn.forward(p, x, x, x, mask)?;
        let x = self
            .norm1
            .forward(p, &add(x, &dropout(&sa, self.dropout, mode)?)?)?;
        let ff = self.ff.forward(p, &x, mode)?;
        self.norm2
            .forward(p, &add(&x, &dropout(&ff, self.dropout, mode)?)?)
    }
}

/// torch.nn.TransformerDecoderLayer, post-norm, ReLU, batch first, no masks.
#[derive(Clone, Debug)]
pub struct TransformerDecoderLayer {
    /// Self-attention over the targets.
    pub self_attn: MultiheadAttention,
    /// Cross-attention from the targets to the memory.
    pub multihead_attn: MultiheadAttention,
    /// The feed-forward block.
    pub ff: FeedForward,
    /// The norm after the self-attention's residual.
    pub norm1: LayerNorm,
    /// The norm after the cross-attention's residual.
    pub norm2: LayerNorm,
    /// The norm after the feed-forward's residual.
    pub norm3: LayerNorm,
    /// Dropout probability on each residual branch.
    pub dropout: f32,
}

impl TransformerDecoderLayer {
    /// Registers `{name}.self_attn.*`, `{name}.multihead_attn.*`, `{name}.linear1/2.*` and `{name}.norm1/2/3.*` for width `d`, `heads` heads and feed-forward width `ffn`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        d: usize,
        heads: usize,
        ffn: usize,
        dropout: f32,
    ) -> Result<Self> {
        Ok(TransformerDecoderLayer {
            self_attn: MultiheadAttention::new(
                ctx,
                store,
                rng,
                &format!("{name}.self_attn"),
                d,
                heads,
            )?,
            multihead_attn: MultiheadAttention::new(
                ctx,
                store,
                rng,
                &format!("{name}.multihead_attn"),
                d,
                heads,
            )?,
            ff: FeedForward::new(ctx, store, rng, name, d, ffn, dropout)?,
            norm1: LayerNorm::new(ctx, store, &format!("{name}.norm1"), d)?,
            norm2: LayerNorm::new(ctx, store, &format!("{name}.norm2"), d)?,
            norm3: LayerNorm::new(ctx, store, &format!("{name}.norm3"), d)?,
            dropout,
        })
    }

    /// tgt [B, Tq, D] attends to itself, then to memory [B, Tm, D].
    pub fn forward(
        &self,
        p: &Bound,
        tgt: &Var,
        memory: &Var,
        tgt_mask: Option<&Tensor>,
        mode: &mut Mode,
    ) -> Result<Var> {
        let sa = self.self_attn.forward(p, tgt, tgt, tgt, tgt_mask)?;
        let x = self
            .norm1
            .forward(p, &add(tgt, &dropout(&sa, self.dropout, mode)?)?)?;
        let ca = self.multihead_attn.forward(p, &x, memory, memory, None)?;
        let x = self
            .norm2
            .forward(p, &add(&x, &dropout(&ca, self.dropout, mode)?)?)?;
        let ff = self.ff.forward(p, &x, mode)?;
        self.norm3
            .forward(p, &add(&x, &dropout(&ff, self.dropout, mode)?)?)
    }
}
