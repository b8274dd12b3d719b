//! Building blocks shared by the trajectory decoders (InterCode's decoder,
//! InterPred, HCTFormer) and the Indexer: a transformer decoder layer over
//! learned queries, the memory projection of concatenated per-frame and
//! per-clip features, and the pose / contact heads.

use std::sync::Arc;

use crate::autograd::{
    elementwise as ag, matmul::matmul_var, reduce::reshape, shape::repeat, shape::slice, Var,
};
use crate::nn::dropout::dropout;
use crate::nn::{Bound, HostRng, Mlp, Mode, ParamStore, TransformerDecoderLayer};
use crate::ops::matmul::Activation;
use crate::runtime::{shape_err, Context, Result};

/// One post-norm TransformerDecoderLayer (1 head, FFN 4D) whose target is a
/// learned query table `{prefix}.queries` [n, D] (the same for every sample)
/// and whose layer is `{prefix}.layers.0`.
#[derive(Clone, Debug)]
pub struct QueryDecoder {
    pub prefix: String,
    pub queries: usize,
    pub dim: usize,
    pub layer: TransformerDecoderLayer,
}

impl QueryDecoder {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        prefix: &str,
        queries: usize,
        dim: usize,
        dropout: f32,
    ) -> Result<QueryDecoder> {
        store.add_learned(ctx, rng, &format!("{prefix}.queries"), &[queries, dim], 1.0)?;
        let layer = TransformerDecoderLayer::new(
            ctx,
            store,
            rng,
            &format!("{prefix}.layers.0"),
            dim,
            1,
            4 * dim,
            dropout,
        )?;
        Ok(QueryDecoder {
            prefix: prefix.to_string(),
            queries,
            dim,
            layer,
        })
    }

    /// memory [B, M, D] -> [B, n, D]. Exactly nn.TransformerDecoderLayer on
    /// the query table repeated B times, computed more cheaply:
    /// - the queries' self-attention does not depend on the sample, so it
    ///   runs once on [1, n, D] and is repeated (also norm1 when no dropout
    ///   is active);
    /// - with one memory token (M = 1) the softmax over keys is 1, so the
    ///   cross-attention is out_proj(v_proj(memory)) for every query and the
    ///   q/k projections are skipped.
    pub fn forward(&self, p: &Bound, memory: &Var, mode: &mut Mode) -> Result<Var> {
        let ms = memory.shape();
        if ms.len() != 3 || ms[2] != self.dim || ms[1] == 0 {
            return Err(shape_err(
                &self.prefix,
                format!("memory {ms:?} must be [B, M, {}] with M >= 1", self.dim),
            ));
        }
        let (b, n, d) = (ms[0], self.queries, self.dim);
        let l = &self.layer;
        let dropping = mode.train && l.dropout > 0.0;
        let q1 = reshape(p.get(&format!("{}.queries", self.prefix))?, &[1, n, d])?;
        let sa = l.self_attn.forward(p, &q1, &q1, &q1, None)?;
        let x = if dropping {
            let sa = dropout(&repeat(&sa, &[b, 1, 1])?, l.dropout, mode)?;
            l.norm1
                .forward(p, &ag::add(&repeat(&q1, &[b, 1, 1])?, &sa)?)?
        } else {
            repeat(&l.norm1.forward(p, &ag::add(&q1, &sa)?)?, &[b, 1, 1])?
        };
        let ca = if ms[1] == 1 {
            let name = &l.multihead_attn.name;
            let w = slice(p.get(&format!("{name}.in_proj_weight"))?, 0, 2 * d, 3 * d)?;
            let bias = slice(p.get(&format!("{name}.in_proj_bias"))?, 0, 2 * d, 3 * d)?;
            let v = matmul_var(memory, &w, Some(&bias), false, true, Activation::None)?;
            let o = matmul_var(
                &v,
                p.get(&format!("{name}.out_proj.weight"))?,
                Some(p.get(&format!("{name}.out_proj.bias"))?),
                false,
                true,
                Activation::None,
            )?;
            if dropping {
                repeat(&o, &[1, n, 1])?
            } else {
                o // [B, 1, D], broadcast over the queries by the add below
            }
        } else {
            l.multihead_attn.forward(p, &x, memory, memory, None)?
        };
        let x = l
            .norm2
            .forward(p, &ag::add(&x, &dropout(&ca, l.dropout, mode)?)?)?;
        let h = l.ff.linear1.forward_act(p, &x, Activation::Relu)?;
        let h = dropout(&h, l.ff.dropout, mode)?;
        let ff = l.ff.linear2.forward(p, &h)?;
        l.norm3
            .forward(p, &ag::add(&x, &dropout(&ff, l.dropout, mode)?)?)
    }
}

/// A part of the memory projection's input.
pub enum Part<'a> {
    /// [B, T, w]: a feature per frame.
    Frame(&'a Var),
    /// [B, w]: a feature per clip, the same for all its frames.
    Clip(&'a Var),
}

/// `relu(Linear(concat(parts) → D))` per frame, with weight
/// `{name}.weight` [D, Σw] and `{name}.bias`, columns in the order of
/// `parts` (as torch.cat then nn.Linear). Computed part by part (a linear
/// map of a concatenation is the sum of the maps of the parts), so the
/// per-clip parts are projected once per clip rather than once per frame.
#[derive(Clone, Debug)]
pub struct MemoryProjection {
    pub name: String,
    pub widths: Vec<usize>,
    pub out: usize,
}

impl MemoryProjection {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        widths: &[usize],
        out: usize,
    ) -> Result<MemoryProjection> {
        let total = widths.iter().sum();
        crate::nn::Linear::new(ctx, store, rng, name, total, out, true)?;
        Ok(MemoryProjection {
            name: name.to_string(),
            widths: widths.to_vec(),
            out,
        })
    }

    /// [B, T, D] from the parts (at least one per-frame part), or [B, 1, D]
    /// when every part is per clip.
    pub fn forward(&self, p: &Bound, parts: &[Part]) -> Result<Var> {
        if parts.len() != self.widths.len() {
            return Err(shape_err(
                &self.name,
                format!("{} parts for {} widths", parts.len(), self.widths.len()),
            ));
        }
        let w = p.get(&format!("{}.weight", self.name))?;
        let bias = p.get(&format!("{}.bias", self.name))?;
        let (mut frame, mut clip): (Option<Var>, Option<Var>) = (None, None);
        let mut off = 0;
        for (part, &width) in parts.iter().zip(&self.widths) {
            let wp = slice(w, 1, off, off + width)?;
            off += width;
            let (x, acc, rank) = match part {
                Part::Frame(x) => (x, &mut frame, 3),
                Part::Clip(x) => (x, &mut clip, 2),
            };
            if x.value.rank() != rank || x.shape()[rank - 1] != width {
                return Err(shape_err(
                    &self.name,
                    format!("a part {:?} does not have width {width}", x.shape()),
                ));
            }
            let y = matmul_var(x, &wp, None, false, true, Activation::None)?;
            *acc = Some(match acc.take() {
                None => y,
                Some(a) => ag::add(&a, &y)?,
            });
        }
        let clip = match clip {
            Some(c) => {
                let b = c.shape()[0];
                reshape(&ag::add(&c, bias)?, &[b, 1, self.out])?
            }
            None => reshape(bias, &[1, 1, self.out])?,
        };
        let z = match frame {
            Some(f) => ag::add(&f, &clip)?,
            None => clip,
        };
        ag::relu(&z)
    }
}

/// The pose head D→128→70 and the contact head D→D→D→778 (logits), named
/// `{prefix}pose_head.*` and `{prefix}contact_head.*` (prefix "" or "decoder.").
#[derive(Clone, Debug)]
pub struct TrajectoryHeads {
    pub pose: Mlp,
    pub contact: Mlp,
}

impl TrajectoryHeads {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        prefix: &str,
        d: usize,
        pose_dims: usize,
        vertices: usize,
    ) -> Result<TrajectoryHeads> {
        Ok(TrajectoryHeads {
            pose: Mlp::new(
                ctx,
                store,
                rng,
                &format!("{prefix}pose_head"),
                &[d, 128, pose_dims],
                false,
            )?,
            contact: Mlp::new(
                ctx,
                store,
                rng,
                &format!("{prefix}contact_head"),
                &[d, d, d, vertices],
                false,
            )?,
        })
    }

    /// h [B, T, D] -> (trajectory [B, T, 70], contact logits [B, T, 778]).
    pub fn forward(&self, p: &Bound, h: &Var) -> Result<(Var, Var)> {
        Ok((self.pose.forward(p, h)?, self.contact.forward(p, h)?))
    }
}
