//! Building blocks shared by the trajectory decoders (InterCode's decoder,
//! InterPred, HCTFormer) and the Indexer: a transformer decoder layer over
//! learned queries, the memory projection of concatenated per-frame and
//! per-clip features, and the pose / contact heads.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::autograd::{
    elementwise as ag, matmul::matmul_var, reduce::reshape, shape::repeat, shape::slice, Var,
};
use crate::nn::dropout::dropout;
use crate::nn::{Bound, HostRng, Mlp, Mode, ParamStore, TransformerDecoderLayer};
use crate::ops::matmul::Activation;
use crate::runtime::{shape_err, Context, Result};

/// A stack of post-norm TransformerDecoderLayers (torch.nn.TransformerDecoder
/// without a final norm) whose target is a learned query table [n, D], the
/// same for every sample. Names: the table is `queries_name`, the layers
/// `{layers_prefix}.{i}`.
#[derive(Clone, Debug)]
pub struct QueryDecoder {
    pub queries_name: String,
    pub queries: usize,
    pub dim: usize,
    pub layers: Vec<TransformerDecoderLayer>,
}

impl QueryDecoder {
    /// One layer with 1 head and FFN 4D, the table `{prefix}.queries` and the
    /// layer `{prefix}.layers.0` (InterCode's decoder, InterPred, the Indexer).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        prefix: &str,
        queries: usize,
        dim: usize,
        dropout: f32,
        init: QueryInit,
    ) -> Result<QueryDecoder> {
        let shape = DecoderShape {
            layers: 1,
            heads: 1,
            ffn: 4 * dim,
            dropout,
            init,
        };
        QueryDecoder::stack(
            ctx,
            store,
            rng,
            &format!("{prefix}.queries"),
            &format!("{prefix}.layers"),
            queries,
            dim,
            shape,
        )
    }

    #[allow(clippy::too_many_arguments)]
    pub fn stack(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        queries_name: &str,
        layers_prefix: &str,
        queries: usize,
        dim: usize,
        shape: DecoderShape,
    ) -> Result<QueryDecoder> {
        match shape.init {
            QueryInit::Random => store.add_learned(ctx, rng, queries_name, &[queries, dim], 1.0)?,
            QueryInit::Sinusoidal => store.add_host(
                ctx,
                queries_name,
                &sinusoidal_table(queries, dim),
                &[queries, dim],
            )?,
        }
        let layers = (0..shape.layers)
            .map(|i| {
                TransformerDecoderLayer::new(
                    ctx,
                    store,
                    rng,
                    &format!("{layers_prefix}.{i}"),
                    dim,
                    shape.heads,
                    shape.ffn,
                    shape.dropout,
                )
            })
            .collect::<Result<_>>()?;
        Ok(QueryDecoder {
            queries_name: queries_name.to_string(),
            queries,
            dim,
            layers,
        })
    }

    /// memory [B, M, D] -> [B, n, D]. Exactly nn.TransformerDecoder on the
    /// query table repeated B times, computed more cheaply:
    /// - the first layer's self-attention does not depend on the sample, so
    ///   it runs once on [1, n, D] and is repeated (also norm1 when no
    ///   dropout is active);
    /// - with one memory token (M = 1) the softmax over keys is 1 in every
    ///   head, so the cross-attention is out_proj(v_proj(memory)) for every
    ///   query and the q/k projections are skipped. T identical memory
    ///   tokens (a per-clip feature repeated over the frames) give the same.
    pub fn forward(&self, p: &Bound, memory: &Var, mode: &mut Mode) -> Result<Var> {
        let ms = memory.shape();
        if ms.len() != 3 || ms[2] != self.dim || ms[1] == 0 {
            return Err(shape_err(
                &self.queries_name,
                format!("memory {ms:?} must be [B, M, {}] with M >= 1", self.dim),
            ));
        }
        let (b, n, d) = (ms[0], self.queries, self.dim);
        let q1 = reshape(p.get(&self.queries_name)?, &[1, n, d])?;
        let mut x: Option<Var> = None;
        for l in &self.layers {
            let dropping = mode.train && l.dropout > 0.0;
            let after_self = match &x {
                None => {
                    let sa = l.self_attn.forward(p, &q1, &q1, &q1, None)?;
                    if dropping {
                        let sa = dropout(&repeat(&sa, &[b, 1, 1])?, l.dropout, mode)?;
                        l.norm1
                            .forward(p, &ag::add(&repeat(&q1, &[b, 1, 1])?, &sa)?)?
                    } else {
                        repeat(&l.norm1.forward(p, &ag::add(&q1, &sa)?)?, &[b, 1, 1])?
                    }
                }
                Some(x) => {
                    let sa = l.self_attn.forward(p, x, x, x, None)?;
                    l.norm1
                        .forward(p, &ag::add(x, &dropout(&sa, l.dropout, mode)?)?)?
                }
            };
            let ca = if ms[1] == 1 {
                let o = one_token_cross_attention(p, l, memory, d)?;
                if dropping {
                    repeat(&o, &[1, n, 1])?
                } else {
                    o // [B, 1, D], broadcast over the queries by the add below
                }
            } else {
                l.multihead_attn
                    .forward(p, &after_self, memory, memory, None)?
            };
            let h = l
                .norm2
                .forward(p, &ag::add(&after_self, &dropout(&ca, l.dropout, mode)?)?)?;
            let f = l.ff.linear1.forward_act(p, &h, Activation::Relu)?;
            let f = dropout(&f, l.ff.dropout, mode)?;
            let ff = l.ff.linear2.forward(p, &f)?;
            x = Some(
                l.norm3
                    .forward(p, &ag::add(&h, &dropout(&ff, l.dropout, mode)?)?)?,
            );
        }
        x.ok_or_else(|| shape_err(&self.queries_name, "a decoder needs at least one layer"))
    }
}

/// The layers, heads, FFN width, dropout and query init of a `QueryDecoder`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecoderShape {
    pub layers: usize,
    pub heads: usize,
    pub ffn: usize,
    pub dropout: f32,
    pub init: QueryInit,
}

/// How a learned query table (one row per frame) starts. Either way it is
/// trained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QueryInit {
    /// `torch.randn`, the official code's `pos_enc`.
    Random,
    /// OUR CHOICE, the default for the per-frame trajectory decoders: the
    /// sinusoidal encoding of the row index (Vaswani et al. 2017), so
    /// neighbouring frames start alike. From randn rows, which Adam moves
    /// by about lr per step, the output path came out lumpy in time for
    /// hundreds of steps (docs/model-diagnosis.md).
    #[default]
    Sinusoidal,
}

impl QueryInit {
    pub fn parse(s: &str) -> anyhow::Result<QueryInit> {
        match s {
            "random" => Ok(QueryInit::Random),
            "sinusoidal" => Ok(QueryInit::Sinusoidal),
            other => anyhow::bail!("unknown query init {other:?}: expected random or sinusoidal"),
        }
    }
}

/// [n, d]: row r holds sin(r·ω_i), cos(r·ω_i) at columns 2i, 2i + 1, with
/// ω_i = 10000^(−2i/d).
pub fn sinusoidal_table(n: usize, d: usize) -> Vec<f32> {
    let mut v = vec![0.0f32; n * d];
    for r in 0..n {
        for c in 0..d {
            let i = (c / 2) as f64;
            let w = 10000f64.powf(-2.0 * i / d as f64);
            let a = r as f64 * w;
            v[r * d + c] = if c % 2 == 0 { a.sin() } else { a.cos() } as f32;
        }
    }
    v
}

/// Cross-attention to a single memory token [B, 1, D]: every head's softmax
/// over one key is 1, so it is out_proj(v_proj(memory)), [B, 1, D].
fn one_token_cross_attention(
    p: &Bound,
    l: &TransformerDecoderLayer,
    memory: &Var,
    d: usize,
) -> Result<Var> {
    let name = &l.multihead_attn.name;
    let w = slice(p.get(&format!("{name}.in_proj_weight"))?, 0, 2 * d, 3 * d)?;
    let bias = slice(p.get(&format!("{name}.in_proj_bias"))?, 0, 2 * d, 3 * d)?;
    let v = matmul_var(memory, &w, Some(&bias), false, true, Activation::None)?;
    matmul_var(
        &v,
        p.get(&format!("{name}.out_proj.weight"))?,
        Some(p.get(&format!("{name}.out_proj.bias"))?),
        false,
        true,
        Activation::None,
    )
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

/// A fixed encoding of the frame index added to each per-frame memory token
/// of InterCode's decoder and InterPred, stored frozen as `name` [T, D]
/// (zeros when off, so a checkpoint says which it was trained with).
///
/// OUR CHOICE, on by default (`--memory-positions`): the official memory
/// tokens carry each frame's own video feature, which tells the frames
/// apart; ours carry the first frame's for every frame (docs/rvq.md,
/// deviation 2), and neither the encoder nor the memory has a position.
/// The decoder's queries could then find their frame's code only by its
/// content.
#[derive(Clone, Debug)]
pub struct MemoryPositions {
    pub name: String,
}

impl MemoryPositions {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        name: &str,
        frames: usize,
        dim: usize,
        on: bool,
    ) -> Result<MemoryPositions> {
        let table = if on {
            sinusoidal_table(frames, dim)
        } else {
            vec![0.0; frames * dim]
        };
        store.add_host(ctx, name, &table, &[frames, dim])?;
        store.frozen.insert(name.to_string());
        Ok(MemoryPositions {
            name: name.to_string(),
        })
    }

    /// memory [B, T, D] + the table.
    pub fn add(&self, p: &Bound, memory: &Var) -> Result<Var> {
        let table = p.get(&self.name)?;
        let s = table.shape().to_vec();
        ag::add(memory, &reshape(table, &[1, s[0], s[1]])?)
    }
}

/// A readout of the clip's mean quantized code (the mean over its frames of
/// [B, T, D]) to a trajectory offset [B, 1, pose], added to every frame of
/// InterCode's decoder output. Its weight `name` [pose, D] starts at zero, so
/// the decoder starts as the official one. Off, the weight stays a frozen
/// zero (a checkpoint says which).
///
/// OUR OPTION, off by default (`--code-readout on`): the official decoder
/// reaches the codes only through the memory projection, where they are 128
/// of its 1440 inputs beside the clip's image and text features, and in 600
/// steps it learned nothing from them about what the world draws at random
/// per clip (the finger offsets and the betas): reading the true trajectory,
/// it reconstructed those as badly as the action mean does
/// (docs/model-diagnosis.md, item 21). The readout fixes that, but the
/// encoder then spends its first quantizer on those draws, which no input
/// shows, so the Indexer can hardly predict it and LatentAct did worse
/// (item 23). The mean over frames averages out the per-frame quantisation
/// noise: a per-frame readout turned it into jitter, and readouts that may
/// change the motion over time (a free map to each frame, or four cosines)
/// fitted the train clips' paths and did worse on val.
#[derive(Clone, Debug)]
pub struct CodeReadout {
    pub name: String,
}

impl CodeReadout {
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        name: &str,
        code_dim: usize,
        pose_dims: usize,
        on: bool,
    ) -> Result<CodeReadout> {
        store.add_host(
            ctx,
            name,
            &vec![0.0; pose_dims * code_dim],
            &[pose_dims, code_dim],
        )?;
        if !on {
            store.frozen.insert(name.to_string());
        }
        Ok(CodeReadout {
            name: name.to_string(),
        })
    }

    /// trajectory [B, T, pose] + mean_t(codes [B, T, D]) · weightᵀ.
    pub fn add(&self, p: &Bound, trajectory: &Var, codes: &Var) -> Result<Var> {
        let w = p.get(&self.name)?;
        let clip = crate::autograd::reduce::mean(codes, 1, true)?;
        let offset = matmul_var(&clip, w, None, false, true, Activation::None)?;
        ag::add(trajectory, &offset)
    }
}
