//! Differentiable fused attention, and the launcher of its backward kernels
//! (kernels/attention_backward.wgsl): the probabilities are recomputed from
//! the forward's row logsumexp, so no Tq x Tk matrix is stored.

use crate::autograd::Var;
use crate::ops::attention::attention;
use crate::runtime::{grid_1d, numel, shape_err, AdapterKind, DType, KernelSpec, Result, Tensor};

const SOURCE: &str = include_str!("../../kernels/attention_backward.wgsl");

pub struct AttentionGrads {
    pub dq: Tensor,
    pub dk: Tensor,
    pub dv: Tensor,
}

/// How many consecutive (batch, head) slices share one mask matrix: the mask
/// is [..lead[..r], tq, tk] for a prefix of the leading axes.
fn mask_div(lead: &[usize], mask: &Tensor, tq: usize, tk: usize) -> Result<usize> {
    let ms = mask.shape();
    let r = ms.len().saturating_sub(2);
    if ms.len() < 2 || ms[r..] != [tq, tk] || r > lead.len() || ms[..r] != lead[..r] {
        return Err(shape_err(
            "attention backward",
            format!("mask {ms:?} must be [.., {tq}, {tk}] with leading axes a prefix of {lead:?}"),
        ));
    }
    Ok(numel(&lead[r..]))
}

/// Gradients of `out = attention(q, k, v, mask, scale)` given dout and the
/// forward's `out` and `lse`.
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
    let name = format!(
        "attention backward q {:?} k {:?} v {:?}",
        q.shape(),
        k.shape(),
        v.shape()
    );
    if dout.shape() != out.shape() {
        return Err(shape_err(
            &name,
            format!("dout {:?} must match out {:?}", dout.shape(), out.shape()),
        ));
    }
    let rank = q.rank();
    let lead = &q.shape()[..rank - 2];
    let (tq, d, tk, dv) = (q.dim(-2), q.dim(-1), k.dim(-2), v.dim(-1));
    let bh = numel(lead);
    let ctx = q.ctx();
    let div = match mask {
        Some(m) => mask_div(lead, m, tq, tk)?,
        None => 1,
    };
    let wg: u32 = if ctx.kind == AdapterKind::Cpu { 8 } else { 64 };
    if d > 128 || dv > 128 {
        return Err(shape_err(
            &name,
            format!("head dims d = {d}, dv = {dv} must be at most 128"),
        ));
    }
    let constants = [("WG", wg as f64)];
    let key = |entry: &str| format!("attention_backward/{entry}/wg{wg}");
    let params = |rows: usize| {
        [
            bh as u32,
            tq as u32,
            tk as u32,
            (rows as u32).div_ceil(wg),
            scale.to_bits(),
            mask.is_some() as u32,
            div as u32,
            d as u32,
            dv as u32,
            0,
            0,
            0,
        ]
    };
    let groups = |rows: usize| grid_1d((bh as u32) * (rows as u32).div_ceil(wg));

    let delta = Tensor::empty(ctx, lse.shape(), DType::F32);
    let k_delta = key("attn_delta");
    let spec = KernelSpec {
        key: &k_delta,
        source: SOURCE,
        entry: "attn_delta",
        constants: &constants,
    };
    ctx.dispatch(
        &name,
        &spec,
        &params(tq),
        &[out.buffer(), dout.buffer(), delta.buffer()],
        groups(tq),
    )?;

    let dummy = Tensor::zeros(ctx, &[1]);
    let mask_buf = mask.unwrap_or(&dummy).buffer();
    let dq = Tensor::empty(ctx, q.shape(), DType::F32);
    let k_dq = key("attn_dq");
    let spec = KernelSpec {
        key: &k_dq,
        source: SOURCE,
        entry: "attn_dq",
        constants: &constants,
    };
    let common = [
        q.buffer(),
        k.buffer(),
        v.buffer(),
        dout.buffer(),
        lse.buffer(),
        delta.buffer(),
        mask_buf,
    ];
    let mut bufs: Vec<&wgpu::Buffer> = common.to_vec();
    bufs.push(dq.buffer());
    ctx.dispatch(&name, &spec, &params(tq), &bufs, groups(tq))?;

    let dk = Tensor::empty(ctx, k.shape(), DType::F32);
    let dvt = Tensor::empty(ctx, v.shape(), DType::F32);
    let k_dkv = key("attn_dkv");
    let spec = KernelSpec {
        key: &k_dkv,
        source: SOURCE,
        entry: "attn_dkv",
        constants: &constants,
    };
    let mut bufs: Vec<&wgpu::Buffer> = common.to_vec();
    bufs.extend([dk.buffer(), dvt.buffer()]);
    ctx.dispatch(&name, &spec, &params(tk), &bufs, groups(tk))?;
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
