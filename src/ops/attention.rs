//! Launchers for `kernels/attention.wgsl` and `kernels/attention_subgroup.wgsl`:
//! fused scaled-dot-product attention (forward) with an online softmax,
//! returning the output and the per-row logsumexp that a backward needs.
//!
//! Variants (the [`ATTENTION`] family, `AttentionVariant::pick`): lavapipe runs `Subgroup` (measured
//! 4-6 GFLOP/s at BH = 32, T = 30..128, d = 64..128, against ~1-1.8 for
//! `Lanes`, whose per-lane K/V loads llvmpipe scalarises); GPUs run
//! `Tiled`, which stages K/V tiles in workgroup memory. On lavapipe head
//! dims are uniforms, so each variant has two pipelines (rows vec4-aligned
//! or not) for every shape; GPUs get them as constants, one pipeline per
//! shape (see kernels/attention.wgsl).
//!
//! Shapes: q [.., Tq, d], k [.., Tk, d], v [.., Tk, dv] with the same
//! leading axes (any number, flattened to BH; none means BH = 1), d and dv
//! at most 512. The optional additive mask is [Tq, Tk], broadcast over all
//! leading axes, or has leading axes that are a prefix of q's, optionally
//! followed by size-1 axes: for q [B, H, Tq, d] that is [B, Tq, Tk],
//! [B, 1, Tq, Tk] (per batch, shared by the heads) or [B, H, Tq, Tk].
//! Masked keys take -inf (or any large negative); a row with every score
//! -inf gets out = 0 and lse = +inf.

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("attention.wgsl");
const SOURCE_SUBGROUP: Source = crate::kernel_source!("attention_subgroup.wgsl");

crate::params! {
    /// Parameters of the forward kernels (`kernels/common/attention_forward.wgsl`).
    pub(crate) struct AttentionParams = Params {
        // batch * heads
        bh: u32,
        // query and key rows per slice
        tq: u32,
        tk: u32,
        // workgroups per (batch, head): ceil(tq / WG)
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
        // tiled: keys per workgroup-memory tile (a multiple of 4)
        tile_keys: u32,
    }
}

const LANES: Kernel<AttentionParams> = Kernel::new(SOURCE, "attention_lanes");
const TILED: Kernel<AttentionParams> = Kernel::new(SOURCE, "attention_tiled");
const SUBGROUP: Kernel<AttentionParams> = Kernel::new(SOURCE_SUBGROUP, "attention_subgroup");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[LANES.info(), TILED.info(), SUBGROUP.info()];
/// Largest head dim of the kernels (their register arrays hold 128 vec4s).
pub const MAX_HEAD_DIM: usize = 512;
/// vec4s of the tiled variant's workgroup tile: 4 keys at d = dv = 512, and
/// the WebGPU minimum of workgroup memory (16 KiB).
const TILE_VEC4: u32 = 1024;

/// Which kernel computes the attention forward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttentionVariant {
    /// One invocation per query row reading K/V from storage (lavapipe).
    Lanes,
    /// As Lanes, with K/V tiles staged in workgroup memory (GPUs).
    Tiled,
    /// One subgroup per workgroup, one row per lane, each K/V element
    /// loaded by one lane and shared by shuffles (lavapipe). Needs a fixed
    /// subgroup size of at most 16.
    Subgroup,
}

/// The attention forward's family (`LATENTACT_VARIANT=attention=tiled`).
pub const ATTENTION: Family<AttentionVariant> = Family::new("attention");

impl KernelVariant for AttentionVariant {
    fn all() -> &'static [AttentionVariant] {
        &[
            AttentionVariant::Lanes,
            AttentionVariant::Tiled,
            AttentionVariant::Subgroup,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            AttentionVariant::Lanes => "lanes",
            AttentionVariant::Tiled => "tiled",
            AttentionVariant::Subgroup => "subgroup",
        }
    }

    /// The subgroup one needs a fixed subgroup size of at most 16.
    fn is_supported(self, ctx: &Context) -> bool {
        self != AttentionVariant::Subgroup || fixed_subgroup_size(ctx).is_some()
    }
}

impl AttentionVariant {
    /// The variant for this adapter: `Tiled` on GPUs; on CPU adapters `Subgroup` with a fixed subgroup size, else `Lanes`.
    pub fn pick(ctx: &Context) -> AttentionVariant {
        match ctx.kind {
            AdapterKind::Cpu if fixed_subgroup_size(ctx).is_some() => AttentionVariant::Subgroup,
            AdapterKind::Cpu => AttentionVariant::Lanes,
            AdapterKind::Gpu => AttentionVariant::Tiled,
        }
    }

    /// Every variant this adapter can run (tests run them all).
    pub fn available(ctx: &Context) -> Vec<AttentionVariant> {
        AttentionVariant::all()
            .iter()
            .copied()
            .filter(|v| v.is_supported(ctx))
            .collect()
    }

    /// Query rows per workgroup: one llvmpipe SIMD vector (8 lanes) keeps
    /// short sequences (T = 30) from idling lanes; on GPUs one warp; the
    /// subgroup variant runs exactly one subgroup.
    fn workgroup_size(self, ctx: &Context) -> u32 {
        match (self, ctx.kind) {
            (AttentionVariant::Subgroup, _) => fixed_subgroup_size(ctx).unwrap_or(8),
            (_, AdapterKind::Cpu) => 8,
            (_, AdapterKind::Gpu) => 32,
        }
    }
}

/// The subgroup size when the adapter has subgroups of one size only, at
/// most 16 (the subgroup kernel's key block), else None.
pub(crate) fn fixed_subgroup_size(ctx: &Context) -> Option<u32> {
    let (lo, hi) = (ctx.info.subgroup_min_size, ctx.info.subgroup_max_size);
    (ctx.has_subgroups() && lo == hi && (1..=16).contains(&lo)).then_some(lo)
}

/// The attention's output and its per-row log-sum-exp (kept for the backward).
pub struct AttentionOutput {
    /// [.., Tq, dv]
    pub out: Tensor,
    /// [.., Tq]: ln sum_j exp(scale * q.k_j + mask_j), +inf for fully
    /// masked rows.
    pub lse: Tensor,
}

/// Attention with the adapter's variant; `scale` defaults to 1/sqrt(d).
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: Option<f32>,
) -> Result<AttentionOutput> {
    attention_with(q, k, v, mask, scale, None)
}

/// Consecutive (batch, head) slices sharing one mask matrix, or an error
/// when the mask's leading axes do not follow the rule of the module doc.
pub(crate) fn mask_div(
    name: &str,
    lead: &[usize],
    mask: &Tensor,
    tq: usize,
    tk: usize,
) -> Result<usize> {
    let ms = mask.shape();
    let bad = |why: &str| {
        shape_err(
            name,
            format!(
                "mask {ms:?} {why}: it must be [{tq}, {tk}] or have leading axes that are a prefix of q's {lead:?} (then size-1 axes)"
            ),
        )
    };
    if ms.len() < 2 || ms[ms.len() - 2..] != [tq, tk] {
        return Err(bad("does not end in [Tq, Tk]"));
    }
    let mut mlead = &ms[..ms.len() - 2];
    while let [rest @ .., 1] = mlead {
        mlead = rest;
    }
    if mlead.len() > lead.len() || lead[..mlead.len()] != *mlead {
        return Err(bad("does not broadcast"));
    }
    Ok(lead[mlead.len()..].iter().product())
}

/// `variant` forces a kernel (tests, benches); `None` picks per adapter.
pub fn attention_with(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: Option<f32>,
    variant: Option<AttentionVariant>,
) -> Result<AttentionOutput> {
    let config = AttentionConfig {
        variant,
        ..AttentionConfig::default()
    };
    attention_config(q, k, v, mask, scale, config)
}

/// Overrides of the per-adapter choices (tests, benches).
#[derive(Clone, Copy, Debug, Default)]
pub struct AttentionConfig {
    /// Force a variant (None: `AttentionVariant::pick`).
    pub variant: Option<AttentionVariant>,
    /// Head dims as pipeline constants (one pipeline per shape, loops the
    /// compiler can unroll) instead of uniforms. None: on GPUs only (the
    /// subgroup variant always takes uniforms).
    pub fixed_dims: Option<bool>,
}

pub(crate) fn dims_as_constants(ctx: &Context, fixed_dims: Option<bool>) -> bool {
    fixed_dims.unwrap_or(ctx.kind == AdapterKind::Gpu)
}

/// As `attention_with`, with every override.
pub fn attention_config(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    scale: Option<f32>,
    config: AttentionConfig,
) -> Result<AttentionOutput> {
    let variant = config.variant;
    let name = format!(
        "attention q {:?} k {:?} v {:?} mask {:?}",
        q.shape(),
        k.shape(),
        v.shape(),
        mask.map(|m| m.shape())
    );
    for (arg, t) in [("q", q), ("k", k), ("v", v)] {
        t.expect_dtype(&name, arg, DType::F32)?;
        if t.rank() < 2 {
            return Err(shape_err(
                &name,
                format!("{arg} needs at least 2 axes [T, d]"),
            ));
        }
    }
    let (rank, lead) = (q.rank(), &q.shape()[..q.rank() - 2]);
    let (tq, d) = (q.dim(-2), q.dim(-1));
    let (tk, dv) = (k.dim(-2), v.dim(-1));
    if k.rank() != rank
        || v.rank() != rank
        || k.shape()[..rank - 2] != *lead
        || v.shape()[..rank - 2] != *lead
    {
        return Err(shape_err(
            &name,
            "q, k and v must have the same leading axes",
        ));
    }
    if k.dim(-1) != d {
        return Err(shape_err(
            &name,
            format!("k's head dim {} differs from q's {d}", k.dim(-1)),
        ));
    }
    if v.dim(-2) != tk {
        return Err(shape_err(
            &name,
            format!("v has {} keys, k has {tk}", v.dim(-2)),
        ));
    }
    if d == 0 || dv == 0 || d > MAX_HEAD_DIM || dv > MAX_HEAD_DIM {
        return Err(shape_err(
            &name,
            format!("head dims d = {d}, dv = {dv} must be in 1..={MAX_HEAD_DIM}"),
        ));
    }
    if tk == 0 {
        return Err(shape_err(&name, "attention over zero keys"));
    }
    let mask_div = match mask {
        Some(m) => {
            m.expect_dtype(&name, "mask", DType::F32)?;
            mask_div(&name, lead, m, tq, tk)?
        }
        None => 1,
    };
    let ctx = q.ctx();
    let bh: usize = lead.iter().product();
    let mut out_shape = lead.to_vec();
    out_shape.extend([tq, dv]);
    let out = AttentionOutput {
        out: Tensor::empty(ctx, &out_shape, DType::F32),
        lse: Tensor::empty(ctx, &out_shape[..rank - 1], DType::F32),
    };
    if bh == 0 || tq == 0 {
        return Ok(out);
    }
    let variant = ATTENTION.pick(
        ctx,
        &name,
        variant,
        |_| true,
        || AttentionVariant::pick(ctx),
    )?;
    if variant == AttentionVariant::Subgroup && fixed_subgroup_size(ctx).is_none() {
        return Err(shape_err(
            &name,
            format!(
                "the subgroup variant needs subgroups of one size <= 16 (adapter: {}..{})",
                ctx.info.subgroup_min_size, ctx.info.subgroup_max_size
            ),
        ));
    }
    let wg = variant.workgroup_size(ctx);
    let (d4, dv4) = (d.div_ceil(4) as u32, dv.div_ceil(4) as u32);
    let aligned = d % 4 == 0 && dv % 4 == 0;
    // The tiled variant's tile holds the K and V rows of `tile_keys` keys (a multiple of 4).
    let tile_vec4 = (ctx.limits.max_compute_workgroup_storage_size / 16).min(TILE_VEC4);
    let tile_keys = (tile_vec4 / (d4 + dv4)).min(16) / 4 * 4;
    // Adapters under 16 KiB of workgroup memory run lanes at the largest dims.
    let variant = if variant == AttentionVariant::Tiled && tile_keys == 0 {
        AttentionVariant::Lanes
    } else {
        variant
    };
    ATTENTION.ran(ctx, variant);
    let tiles = (tq as u32).div_ceil(wg);
    let groups = (bh as u64) * tiles as u64;
    if groups > u32::MAX as u64 {
        return Err(shape_err(&name, "too many query rows for one dispatch"));
    }
    let scale = scale.unwrap_or(1.0 / (d as f32).sqrt());
    let params = AttentionParams {
        bh: bh as u32,
        tq: tq as u32,
        tk: tk as u32,
        tiles,
        scale,
        has_mask: mask.is_some() as u32,
        mask_div: mask_div as u32,
        d: d as u32,
        dv: dv as u32,
        d4,
        dv4,
        tile_keys,
    };
    let kernel = match variant {
        AttentionVariant::Lanes => &LANES,
        AttentionVariant::Tiled => &TILED,
        AttentionVariant::Subgroup => &SUBGROUP,
    };
    // With head dims as uniforms one pipeline per (variant, alignment)
    // serves every d and dv; as constants (GPUs) there is one per shape.
    let fixed = variant != AttentionVariant::Subgroup && dims_as_constants(ctx, config.fixed_dims);
    let mut constants = vec![("ALIGNED", aligned as u32 as f64)];
    if fixed {
        constants.extend([("D4C", d4 as f64), ("DV4C", dv4 as f64)]);
    }
    match variant {
        AttentionVariant::Subgroup => constants.push(("SG", wg as f64)),
        AttentionVariant::Lanes => constants.push(("WG", wg as f64)),
        AttentionVariant::Tiled => {
            constants.extend([("WG", wg as f64), ("TILE_VEC4", tile_vec4 as f64)])
        }
    }
    let dummy;
    let mask_buf = match mask {
        Some(m) => m.buffer(),
        None => {
            dummy = Tensor::empty(ctx, &[1], DType::F32);
            dummy.buffer()
        }
    };
    ctx.launch(kernel)
        .label(&name)
        .constants(&constants)
        .params(&params)
        .bind(&[
            q.buffer(),
            k.buffer(),
            v.buffer(),
            out.out.buffer(),
            out.lse.buffer(),
            mask_buf,
        ])
        .grid(grid_1d(groups as u32))?;
    Ok(out)
}

/// `latentact kernel run attention` (registered in the op table, src/op_table.rs).
pub const ATTENTION_OP: KernelOp = KernelOp {
    name: "attention",
    about: "y = softmax(scale * q k^T + mask) v over the last two axes, lse = row logsumexp; inputs q [..,Tq,d], k [..,Tk,d], v [..,Tk,dv], optional mask [Tq,Tk] or [B,..,Tq,Tk] (additive); attr scale (default 1/sqrt(d))",
    run: |inp, attrs| {
        let scale = match attrs.get("scale") {
            Some(_) => Some(attrs.f32_or("scale", 0.0)?),
            None => None,
        };
        let r = attention(
            inp.get("attention", "q")?,
            inp.get("attention", "k")?,
            inp.get("attention", "v")?,
            inp.opt("mask"),
            scale,
        )?;
        Ok(vec![("y".into(), r.out), ("lse".into(), r.lse)])
    },
};

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(ctx: &std::sync::Arc<Context>) -> Result<Vec<crate::ops::BenchCase>> {
    use crate::ops::BenchCase;
    let mut cases = Vec::new();
    // 32 (batch x heads) slices of self-attention: T = 30 is the model's
    // horizon, 128 a longer sequence; d = 64 and 128, and the paper
    // preset's single head of 512 at T = 30.
    let bh = 32;
    for (t, d) in [(30, 64), (30, 128), (128, 64), (128, 128), (30, 512)] {
        let data: Vec<f32> = (0..bh * t * d)
            .map(|i| ((i * 7919) % 1000) as f32 * 0.002 - 1.0)
            .collect();
        let x = Tensor::from_slice(ctx, &data, &[bh, t, d])?;
        cases.push(BenchCase {
            name: "attention/fused".into(),
            shape: vec![bh, t, t, d],
            flops: Some(4.0 * (bh * t * t * d) as f64),
            bytes: None,
            run: Box::new(move || attention(&x, &x, &x, None, None).map(|_| ())),
        });
    }
    Ok(cases)
}
