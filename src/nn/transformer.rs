//! Post-norm transformer layers as torch.nn.TransformerEncoderLayer /
//! TransformerDecoderLayer (batch_first, ReLU, norm_first = False), with
//! PyTorch's parameter names.

use std::sync::Arc;

use crate::autograd::{elementwise::add, Var};
use crate::nn::dropout::{dropout, Mode};
use crate::nn::{Bound, HostRng, LayerNorm, Linear, MultiheadAttention, ParamStore};
use crate::ops::matmul::Activation;
use crate::runtime::{Context, Result, Tensor};

#[derive(Clone, Debug)]
pub struct FeedForward {
    pub linear1: Linear,
    pub linear2: Linear,
    pub dropout: f32,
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
        })
    }

    /// linear2(dropout(relu(linear1(x)))), ReLU fused into the first matmul.
    fn forward(&self, p: &Bound, x: &Var, mode: &mut Mode) -> Result<Var> {
        let h = self.linear1.forward_act(p, x, Activation::Relu)?;
        let h = dropout(&h, self.dropout, mode)?;
        self.linear2.forward(p, &h)
    }
}

#[derive(Clone, Debug)]
pub struct TransformerEncoderLayer {
    pub self_attn: MultiheadAttention,
    pub ff: FeedForward,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub dropout: f32,
}

impl TransformerEncoderLayer {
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

#[derive(Clone, Debug)]
pub struct TransformerDecoderLayer {
    pub self_attn: MultiheadAttention,
    pub multihead_attn: MultiheadAttention,
    pub ff: FeedForward,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub norm3: LayerNorm,
    pub dropout: f32,
}

impl TransformerDecoderLayer {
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
