//! Differentiable fused attention, and the launcher of its backward kernels
//! (kernels/attention_backward.wgsl, kernels/attention_backward_subgroup.wgsl):
//! the probabilities are recomputed from the forward's row logsumexp. The
//! first kernel (one invocation per query row) writes P and dS into a
//! [slices, Tq, Tk] matrix that the second (one per key row) reads for dK
//! and dV, so no score is computed twice; the forward stores no such
//! matrix.
//!
//! Variants (the [`ATTENTION_BACKWARD`] family, `BackwardVariant::pick`): lavapipe runs `Subgroup` when the
//! adapter has one fixed subgroup size (as the forward does; the backward
//! then costs 2.5-3x the forward at [32 slices, T = 30, d = 64..512]),
//! else `Lanes`, which GPUs run with the head dims as pipeline constants.
//! Head dims up to 512, masks as in the forward.

use crate::autograd::Var;
use crate::ops::attention::{
    attention, dims_as_constants, fixed_subgroup_size, mask_div, MAX_HEAD_DIM,
};
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, numel, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("attention_backward.wgsl");
const SOURCE_SUBGROUP: Source = crate::kernel_source!("attention_backward_subgroup.wgsl");

crate::params! {
    /// Parameters of the backward kernels (`kernels/common/attention_backward_rows.wgsl`).
    pub(crate) struct AttentionBackwardParams = Params {
        // slices of this launch, and the first one
        nb: u32,
        s0: u32,
        // query and key rows per slice
        tq: u32,
        tk: u32,
        // workgroups per slice: ceil(rows / WG)
        tiles: u32,
        scale: f32,
        // whether a mask is bound, and how many consecutive slices share one
        // [tq, tk] mask matrix
        has_mask: u32,
        mask_div: u32,
        // head dims of q/k and of v/out, then in vec4s
        d: u32,
        dv: u32,
        d4: u32,
        dv4: u32,
    }
}

const BWD_Q: Kernel<AttentionBackwardParams> = Kernel::new(SOURCE, "attn_bwd_q");
const BWD_KV: Kernel<AttentionBackwardParams> = Kernel::new(SOURCE, "attn_bwd_kv");
const BWD_Q_SUBGROUP: Kernel<AttentionBackwardParams> =
    Kernel::new(SOURCE_SUBGROUP, "attn_bwd_q_subgroup");
const BWD_KV_SUBGROUP: Kernel<AttentionBackwardParams> =
    Kernel::new(SOURCE_SUBGROUP, "attn_bwd_kv_subgroup");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    BWD_Q.info(),
    BWD_KV.info(),
    BWD_Q_SUBGROUP.info(),
    BWD_KV_SUBGROUP.info(),
];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
/// Which kernel computes the attention backward.
pub enum BackwardVariant {
    /// One invocation per output row, every lane reading the shared rows.
    Lanes,
    /// One subgroup per workgroup, shared rows loaded once per subgroup and
    /// passed on by shuffles (lavapipe). Needs a fixed subgroup size <= 16.
    Subgroup,
}

/// The attention backward's family (`LATENTACT_VARIANT=attention_backward=lanes`).
pub const ATTENTION_BACKWARD: Family<BackwardVariant> = Family::new("attention_backward");

impl KernelVariant for BackwardVariant {
    fn all() -> &'static [BackwardVariant] {
        &[BackwardVariant::Lanes, BackwardVariant::Subgroup]
    }

    fn name(self) -> &'static str {
        match self {
            BackwardVariant::Lanes => "lanes",
            BackwardVariant::Subgroup => "subgroup",
        }
    }

    /// The subgroup one needs a fixed subgroup size of at most 16.
    fn is_supported(self, ctx: &Context) -> bool {
        self != BackwardVariant::Subgroup || fixed_subgroup_size(ctx).is_some()
    }
}

impl BackwardVariant {
    /// The variant for this adapter: `Subgroup` on CPU adapters with a fixed subgroup size, else `Lanes`.
    pub fn pick(ctx: &Context) -> BackwardVariant {
        match ctx.kind {
            AdapterKind::Cpu if fixed_subgroup_size(ctx).is_some() => BackwardVariant::Subgroup,
            _ => BackwardVariant::Lanes,
        }
    }

    /// Every variant this adapter can run (tests run them all).
    pub fn available(ctx: &Context) -> Vec<BackwardVariant> {
        BackwardVariant::all()
            .iter()
            .copied()
            .filter(|v| v.is_supported(ctx))
            .collect()
    }
}

/// Gradients of the fused attention's inputs.
pub struct AttentionGrads {
    /// Gradient of the queries, the shape of q.
    pub dq: Tensor,
    /// Gradient of the keys, the shape of k.
    pub dk: Tensor,
    /// Gradient of the values, the shape of v.
    pub dv: Tensor,
}

/// Gradients of `out = attention(q, k, v, mask, scale)` given dout and the
/// forward's `out` and `lse`, with the adapter's variant.
#[allow(clippy::too_many_arguments)]
pub fn attention_backward(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: f32,
    out: &Tensor,
    lse: &Tensor,
    dout: &Tensor,
) -> Result<AttentionGrads> {
    attention_backward_with(
        q,
        k,
        v,
        mask,
        scale,
        out,
        lse,
        dout,
        BackwardConfig::default(),
    )
}

/// Overrides of `attention_backward_with` (tests, benches).
#[derive(Clone, Copy, Debug, Default)]
pub struct BackwardConfig {
    /// None: the adapter's variant.
    pub variant: Option<BackwardVariant>,
    /// At most this many slices per launch (None: as many as the storage
    /// binding limit allows for the P/dS matrix).
    pub launch_slices: Option<usize>,
    /// Head dims as pipeline constants, as in the forward's
    /// `AttentionConfig::fixed_dims` (None: on GPUs only).
    pub fixed_dims: Option<bool>,
}

/// As `attention_backward`, with overrides.
#[allow(clippy::too_many_arguments)]
pub fn attention_backward_with(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: f32,
    out: &Tensor,
    lse: &Tensor,
    dout: &Tensor,
    config: BackwardConfig,
) -> Result<AttentionGrads> {
    let name = format!(
        "attention backward q {:?} k {:?} v {:?}",
        q.shape(),
        k.shape(),
        v.shape()
    );
    for (arg, t) in [
        ("q", q),
        ("k", k),
        ("v", v),
        ("out", out),
        ("lse", lse),
        ("dout", dout),
    ] {
        t.expect_dtype(&name, arg, DType::F32)?;
    }
    let rank = q.rank();
    if rank < 2 || k.rank() != rank || v.rank() != rank {
        return Err(shape_err(
            &name,
            "q, k and v need the same rank, at least 2",
        ));
    }
    let lead = &q.shape()[..rank - 2];
    let (tq, d, tk, dv) = (q.dim(-2), q.dim(-1), k.dim(-2), v.dim(-1));
    if k.shape()[..rank - 2] != *lead
        || v.shape()[..rank - 2] != *lead
        || k.dim(-1) != d
        || v.dim(-2) != tk
    {
        return Err(shape_err(
            &name,
            "k must be [.., Tk, d] and v [.., Tk, dv] with q's leading axes",
        ));
    }
    let mut out_shape = lead.to_vec();
    out_shape.extend([tq, dv]);
    if dout.shape() != out.shape()
        || out.shape() != out_shape
        || lse.shape() != &out_shape[..rank - 1]
    {
        return Err(shape_err(
            &name,
            format!(
                "dout {:?}, out {:?} and lse {:?} must be {out_shape:?}, {out_shape:?} and {:?}",
                dout.shape(),
                out.shape(),
                lse.shape(),
                &out_shape[..rank - 1]
            ),
        ));
    }
    if d == 0 || dv == 0 || d > MAX_HEAD_DIM || dv > MAX_HEAD_DIM {
        return Err(shape_err(
            &name,
            format!("head dims d = {d}, dv = {dv} must be in 1..={MAX_HEAD_DIM}"),
        ));
    }
    let bh = numel(lead);
    let ctx = q.ctx();
    let div = match mask {
        Some(m) => mask_div(&name, lead, m, tq, tk)?,
        None => 1,
    };
    if tk == 0 {
        return Err(shape_err(&name, "attention over zero keys"));
    }
    if bh == 0 || tq == 0 {
        // No queries: nothing flows into k and v.
        return Ok(AttentionGrads {
            dq: Tensor::zeros(ctx, q.shape()),
            dk: Tensor::zeros(ctx, k.shape()),
            dv: Tensor::zeros(ctx, v.shape()),
        });
    }
    let (dq, dk, dvt) = (
        Tensor::empty(ctx, q.shape(), DType::F32),
        Tensor::empty(ctx, k.shape(), DType::F32),
        Tensor::empty(ctx, v.shape(), DType::F32),
    );
    let variant = ATTENTION_BACKWARD.choose(
        ctx,
        &name,
        config.variant,
        |_| true,
        || BackwardVariant::pick(ctx),
    )?;
    let (wg, kernels) = match variant {
        BackwardVariant::Lanes => (
            if ctx.kind == AdapterKind::Cpu { 8 } else { 32 },
            [&BWD_Q, &BWD_KV],
        ),
        BackwardVariant::Subgroup => (
            fixed_subgroup_size(ctx).ok_or_else(|| {
                shape_err(
                    &name,
                    format!(
                        "the subgroup variant needs subgroups of one size <= 16 (adapter: {}..{})",
                        ctx.info.subgroup_min_size, ctx.info.subgroup_max_size
                    ),
                )
            })?,
            [&BWD_Q_SUBGROUP, &BWD_KV_SUBGROUP],
        ),
    };
    let aligned = d % 4 == 0 && dv % 4 == 0;
    let (d4, dv4) = (d.div_ceil(4), dv.div_ceil(4));
    let fixed = variant == BackwardVariant::Lanes && dims_as_constants(ctx, config.fixed_dims);
    let group_size = if variant == BackwardVariant::Lanes {
        "WG"
    } else {
        "SG"
    };
    let mut constants = vec![("ALIGNED", aligned as u32 as f64), (group_size, wg as f64)];
    if fixed {
        constants.extend([("D4C", d4 as f64), ("DV4C", dv4 as f64)]);
    }
    // Slices per launch: their P/dS matrix within one storage binding.
    let per_slice = (tq * tk * 8) as u64;
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    if per_slice > limit {
        return Err(shape_err(
            &name,
            format!("the [{tq}, {tk}] probability matrix of one slice exceeds the adapter's {limit}-byte storage binding limit"),
        ));
    }
    let chunk = ((limit / per_slice) as usize)
        .min(config.launch_slices.unwrap_or(usize::MAX))
        .clamp(1, bh);
    let pds = Tensor::empty(ctx, &[chunk, tq, tk, 2], DType::F32);
    let dummy = Tensor::zeros(ctx, &[1]);
    let mask_buf = mask.unwrap_or(&dummy).buffer();
    for s0 in (0..bh).step_by(chunk) {
        let nb = chunk.min(bh - s0);
        let params = |rows: usize| AttentionBackwardParams {
            nb: nb as u32,
            s0: s0 as u32,
            tq: tq as u32,
            tk: tk as u32,
            tiles: (rows as u32).div_ceil(wg),
            scale,
            has_mask: mask.is_some() as u32,
            mask_div: div as u32,
            d: d as u32,
            dv: dv as u32,
            d4: d4 as u32,
            dv4: dv4 as u32,
        };
        let groups = |rows: usize| grid_1d((nb as u32) * (rows as u32).div_ceil(wg));
        ctx.launch(kernels[0])
            .label(&name)
            .constants(&constants)
            .params(&params(tq))
            .bind(&[
                q.buffer(),
                k.buffer(),
                v.buffer(),
                out.buffer(),
                dout.buffer(),
                lse.buffer(),
                mask_buf,
                dq.buffer(),
                pds.buffer(),
            ])
            .grid(groups(tq))?;
        ctx.launch(kernels[1])
            .label(&name)
            .constants(&constants)
            .params(&params(tk))
            .bind(&[
                q.buffer(),
                dout.buffer(),
                pds.buffer(),
                dk.buffer(),
                dvt.buffer(),
            ])
            .grid(groups(tk))?;
    }
    Ok(AttentionGrads { dq, dk, dv: dvt })
}

/// softmax(scale q kᵀ + mask) v over the last two axes; the mask is a constant.
pub fn attention_var(
    q: &Var,
    k: &Var,
    v: &Var,
    mask: Option<&Tensor>,
    scale: Option<f32>,
) -> Result<Var> {
    let scale = scale.unwrap_or(1.0 / (q.value.dim(-1) as f32).sqrt());
    let fwd = attention(&q.value, &k.value, &v.value, mask, Some(scale))?;
    let (qv, kv, vv) = (q.value.clone(), k.value.clone(), v.value.clone());
    let (outv, lse) = (fwd.out.clone(), fwd.lse);
    let mask = mask.cloned();
    Ok(q.tape().record(
        "attention",
        &[q, k, v],
        fwd.out,
        Box::new(move |g| {
            let gr = attention_backward(&qv, &kv, &vv, mask.as_ref(), scale, &outv, &lse, g)?;
            Ok(vec![Some(gr.dq), Some(gr.dk), Some(gr.dv)])
        }),
    ))
}
