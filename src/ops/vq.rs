//! Launchers for `kernels/vq.wgsl`: squared L2 distances between rows of x
//! [N, D] and a codebook [K, D], and the nearest code per row (u32, lowest
//! index on ties). Distances use the expanded ||x||^2 - 2 x.c + ||c||^2 form
//! (a register-blocked kernel of 4 rows x 4 codes or 12 x 8 per invocation,
//! or, on CPU adapters, the matmul kernel's dot products finished in place),
//! clamped at 0.

use std::sync::Arc;

use crate::ops::matmul::{matmul, MatmulOpts};
use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::ops::BenchCase;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("vq.wgsl");
const SOURCE_R12C8: Source = crate::kernel_source!("vq_r12c8.wgsl");

crate::params! {
    /// Parameters of the distance kernels (`kernels/common/vq_params.wgsl`).
    pub(crate) struct VqParams = Params {
        n: u32,
        k: u32,
        d: u32,
        // Rows of the matrix sq_norms reads.
        rows: u32,
    }
}

const SQ_NORMS: Kernel<VqParams> = Kernel::new(SOURCE, "sq_norms");
const DISTANCES_R4C4: Kernel<VqParams> = Kernel::new(SOURCE, "distances_r4c4");
const DISTANCES_R4C4_VEC4: Kernel<VqParams> = Kernel::new(SOURCE, "distances_r4c4_vec4");
const DISTANCES_R12C8_VEC4: Kernel<VqParams> = Kernel::new(SOURCE_R12C8, "distances_r12c8_vec4");
const ARGMIN_ROWS: Kernel<VqParams> = Kernel::new(SOURCE, "argmin_rows");
const FROM_DOTS: Kernel<VqParams> = Kernel::new(SOURCE, "from_dots");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    SQ_NORMS.info(),
    DISTANCES_R4C4.info(),
    DISTANCES_R4C4_VEC4.info(),
    DISTANCES_R12C8_VEC4.info(),
    ARGMIN_ROWS.info(),
    FROM_DOTS.info(),
];
const WORKGROUP: u32 = 64;

/// Distance kernel variants (see the WGSL headers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VqVariant {
    /// `vq.wgsl`: 4 rows x 4 codes per invocation, vec4 loads when D % 4 == 0.
    R4C4,
    /// `vq_r12c8.wgsl`: 12 rows x 8 codes; needs D % 4 == 0.
    R12C8,
    /// The dot products from the matmul kernel (x @ codebook^T), then
    /// `from_dots` in place; any D. The default on CPU adapters.
    Matmul,
}

/// The VQ distances' family (`LATENTACT_VARIANT=vq=r4c4`).
pub const VQ: Family<VqVariant> = Family::new("vq");

impl KernelVariant for VqVariant {
    fn all() -> &'static [VqVariant] {
        &[VqVariant::Matmul, VqVariant::R12C8, VqVariant::R4C4]
    }

    fn name(self) -> &'static str {
        match self {
            VqVariant::R4C4 => "r4c4",
            VqVariant::R12C8 => "r12c8",
            VqVariant::Matmul => "matmul",
        }
    }

    /// Every adapter runs them all (R12C8's limit is a shape: D % 4 == 0).
    fn is_supported(self, _: &Context) -> bool {
        true
    }
}

impl VqVariant {
    /// (rows, codes) per invocation of the distance blocks.
    fn block(self) -> (usize, usize) {
        match self {
            VqVariant::R4C4 => (4, 4),
            VqVariant::R12C8 => (12, 8),
            VqVariant::Matmul => (1, 1),
        }
    }
}

fn check(x: &Tensor, codebook: &Tensor) -> Result<(String, usize, usize, usize)> {
    let op = format!("vq x {:?} codebook {:?}", x.shape(), codebook.shape());
    x.expect_dtype(&op, "x", DType::F32)?;
    codebook.expect_dtype(&op, "codebook", DType::F32)?;
    let (xs, cs) = (x.shape(), codebook.shape());
    if xs.len() != 2 || cs.len() != 2 {
        return Err(shape_err(&op, "x must be [N, D] and codebook [K, D]"));
    }
    if xs[1] != cs[1] {
        return Err(shape_err(
            &op,
            format!(
                "x has D = {} but the codebook's codes have D = {}",
                xs[1], cs[1]
            ),
        ));
    }
    if cs[0] == 0 {
        return Err(shape_err(&op, "the codebook is empty"));
    }
    let (n, k, d) = (xs[0], cs[0], xs[1]);
    if n * k > u32::MAX as usize || n * d > u32::MAX as usize || k * d > u32::MAX as usize {
        return Err(shape_err(&op, "tensors too large for 32-bit indexing"));
    }
    Ok((op, n, k, d))
}

fn sq_norms(op: &str, m: &Tensor, rows: usize, d: usize) -> Result<Tensor> {
    let ctx = m.ctx();
    let out = Tensor::empty(ctx, &[rows], DType::F32);
    ctx.launch(&SQ_NORMS)
        .label(&format!("{op} (norms)"))
        .params(&VqParams {
            n: 0,
            k: 0,
            d: d as u32,
            rows: rows as u32,
        })
        .bind(&[m.buffer(), out.buffer()])
        .grid(grid_1d((rows as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

/// dist [N, K] with dist[r, j] = ||x_r - c_j||^2 (clamped at 0).
pub fn vq_distances(x: &Tensor, codebook: &Tensor) -> Result<Tensor> {
    vq_distances_with(x, codebook, None)
}

/// `vq_distances` with a chosen kernel variant (None: the adapter's best).
pub fn vq_distances_with(
    x: &Tensor,
    codebook: &Tensor,
    variant: Option<VqVariant>,
) -> Result<Tensor> {
    let (op, n, k, d) = check(x, codebook)?;
    if variant == Some(VqVariant::R12C8) && d % 4 != 0 {
        return Err(shape_err(&op, "variant R12C8 needs D % 4 == 0"));
    }
    let ctx = x.ctx();
    let fits = |v| v != VqVariant::R12C8 || d % 4 == 0;
    let variant = VQ.choose(ctx, &op, variant, fits, || {
        if ctx.kind == AdapterKind::Cpu {
            VqVariant::Matmul
        } else {
            VqVariant::R4C4
        }
    })?;
    let dist = Tensor::empty(ctx, &[n, k], DType::F32);
    if n == 0 {
        return Ok(dist);
    }
    let x_norms = sq_norms(&op, x, n, d)?;
    let c_norms = sq_norms(&op, codebook, k, d)?;
    let params = VqParams {
        n: n as u32,
        k: k as u32,
        d: d as u32,
        rows: 0,
    };
    if variant == VqVariant::Matmul {
        let opts = MatmulOpts {
            trans_b: true,
            ..MatmulOpts::default()
        };
        let dots = matmul(x, codebook, &opts)?;
        ctx.launch(&FROM_DOTS)
            .label(&op)
            .params(&params)
            .bind(&[x_norms.buffer(), c_norms.buffer(), dots.buffer()])
            .grid(grid_1d(((n * k) as u32).div_ceil(WORKGROUP)))?;
        return Ok(dots);
    }
    let kernel = match variant {
        VqVariant::Matmul => unreachable!("handled above"),
        VqVariant::R12C8 => &DISTANCES_R12C8_VEC4,
        VqVariant::R4C4 if d % 4 == 0 => &DISTANCES_R4C4_VEC4,
        VqVariant::R4C4 => &DISTANCES_R4C4,
    };
    let (row_block, code_block) = variant.block();
    let code_groups = (k.div_ceil(code_block) as u32).div_ceil(WORKGROUP);
    let [ry, rz, _] = grid_1d(n.div_ceil(row_block) as u32);
    ctx.launch(kernel)
        .label(&op)
        .params(&params)
        .bind(&[
            x.buffer(),
            codebook.buffer(),
            x_norms.buffer(),
            c_norms.buffer(),
            dist.buffer(),
        ])
        .grid([code_groups, ry, rz])?;
    Ok(dist)
}

/// Index of the smallest entry per row of dist [N, K] (the first on ties).
pub fn argmin_rows(dist: &Tensor) -> Result<Tensor> {
    let op = format!("argmin_rows dist {:?}", dist.shape());
    dist.expect_dtype(&op, "dist", DType::F32)?;
    if dist.rank() != 2 || dist.shape()[1] == 0 {
        return Err(shape_err(&op, "dist must be [N, K] with K >= 1"));
    }
    let (n, k) = (dist.shape()[0], dist.shape()[1]);
    let ctx = dist.ctx();
    let idx = Tensor::empty(ctx, &[n], DType::U32);
    ctx.launch(&ARGMIN_ROWS)
        .label(&op)
        .params(&VqParams {
            n: n as u32,
            k: k as u32,
            d: 0,
            rows: 0,
        })
        .bind(&[dist.buffer(), idx.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(idx)
}

/// Nearest code per row of x: indices `[N]` (u32).
pub fn vq_nearest(x: &Tensor, codebook: &Tensor) -> Result<Tensor> {
    argmin_rows(&vq_distances(x, codebook)?)
}

/// Nearest code per row and the full distance matrix: (indices `[N]` u32,
/// distances [N, K]).
pub fn vq_nearest_with_distances(x: &Tensor, codebook: &Tensor) -> Result<(Tensor, Tensor)> {
    let dist = vq_distances(x, codebook)?;
    Ok((argmin_rows(&dist)?, dist))
}

/// `latentact kernel run vq_nearest` (registered in the op table, src/op_table.rs).
pub const VQ_NEAREST_OP: KernelOp = KernelOp {
    name: "vq_nearest",
    about: "indices [N] (u32) = argmin_j ||x_r - c_j||^2 (lowest index on ties), distances [N,K]; inputs x [N,D], codebook [K,D]",
    run: |inp: &Inputs, _attrs: &Attrs| {
        let (indices, distances) = vq_nearest_with_distances(
            inp.get("vq_nearest", "x")?,
            inp.get("vq_nearest", "codebook")?,
        )?;
        Ok(vec![
            ("indices".into(), indices),
            ("distances".into(), distances),
        ])
    },
};

/// The paper preset's codebook search: N = 960 (batch 32 x T 30) rows
/// against K = 512 codes of D = 512.
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (n, k, d) = (960, 512, 512);
    let x = Tensor::full(ctx, 0.5, &[n, d]);
    let c = Tensor::full(ctx, 0.25, &[k, d]);
    let mut cases = Vec::new();
    for variant in VQ.bench_variants(ctx) {
        let (x, c) = (x.clone(), c.clone());
        cases.push(BenchCase {
            name: format!("vq/nearest {variant:?}"),
            shape: vec![n, k, d],
            flops: Some(2.0 * (n * k * d) as f64),
            bytes: None,
            run: Box::new(move || {
                argmin_rows(&vq_distances_with(&x, &c, Some(variant))?).map(|_| ())
            }),
        });
    }
    Ok(cases)
}
