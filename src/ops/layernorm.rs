//! Launchers for `kernels/layernorm.wgsl` and `kernels/layernorm_subgroup.wgsl`:
//! layer norm over the last axis with optional weight and bias, returning
//! the per-row mean and rstd as well (the backward's saved tensors).

use crate::ops::reduce::RowVariant;
use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::Family;
use crate::runtime::{grid_1d, shape_err, Context, DType, Result, Tensor};

/// The layer norm family (`LATENTACT_VARIANT=layernorm=rows`), the row kernels of
/// [`RowVariant`].
pub const LAYERNORM: Family<RowVariant> = Family::new("layernorm");

const SOURCE: Source = crate::kernel_source!("layernorm.wgsl");
const SOURCE_SUBGROUP: Source = crate::kernel_source!("layernorm_subgroup.wgsl");

crate::params! {
    /// Parameters of the forward kernels (`kernels/common/layernorm_bindings.wgsl`).
    pub(crate) struct LayerNormParams = Params {
        rows: u32,
        n: u32,
        has_weight: u32,
        has_bias: u32,
        eps: f32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
}

const LANES_VEC4: Kernel<LayerNormParams> = Kernel::new(SOURCE, "layernorm_lanes_vec4");
const LANES: Kernel<LayerNormParams> = Kernel::new(SOURCE, "layernorm_lanes");
const ROWS: Kernel<LayerNormParams> = Kernel::new(SOURCE, "layernorm_rows");
const ROWS_SUBGROUP: Kernel<LayerNormParams> =
    Kernel::new(SOURCE_SUBGROUP, "layernorm_rows_subgroup");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    LANES_VEC4.info(),
    LANES.info(),
    ROWS.info(),
    ROWS_SUBGROUP.info(),
];

/// PyTorch's default.
pub const DEFAULT_EPS: f32 = 1e-5;

/// A layer norm's output and the row statistics its backward reuses.
pub struct LayerNormOutput {
    /// Same shape as x.
    pub y: Tensor,
    /// Per row: x's shape without the last axis.
    pub mean: Tensor,
    /// Per row 1 / sqrt(biased var + eps).
    pub rstd: Tensor,
}

/// Layer norm over the last axis of `x`: `weight` and `bias` have shape `[n]`
/// where n is x's last axis; either may be absent (as 1 and 0).
pub fn layer_norm(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
) -> Result<LayerNormOutput> {
    layer_norm_with(x, weight, bias, eps, None)
}

/// `variant` forces a kernel (tests, benches); `None` picks per adapter.
pub fn layer_norm_with(
    x: &Tensor,
    weight: Option<&Tensor>,
    bias: Option<&Tensor>,
    eps: f32,
    variant: Option<RowVariant>,
) -> Result<LayerNormOutput> {
    let name = format!(
        "layer_norm x {:?} weight {:?} bias {:?}",
        x.shape(),
        weight.map(|w| w.shape()),
        bias.map(|b| b.shape())
    );
    x.expect_dtype(&name, "x", DType::F32)?;
    if x.rank() == 0 {
        return Err(shape_err(&name, "x must have at least one axis"));
    }
    let n = x.dim(-1);
    for (arg, t) in [("weight", weight), ("bias", bias)] {
        if let Some(t) = t {
            t.expect_dtype(&name, arg, DType::F32)?;
            if t.shape() != [n] {
                return Err(shape_err(
                    &name,
                    format!("{arg} {:?} must be [{n}], the last axis of x", t.shape()),
                ));
            }
        }
    }
    if eps.is_nan() || eps < 0.0 {
        return Err(shape_err(&name, format!("eps {eps} must be >= 0")));
    }
    let ctx = x.ctx();
    let row_shape = &x.shape()[..x.rank() - 1];
    let rows = row_shape.iter().product::<usize>();
    let out = LayerNormOutput {
        y: Tensor::empty(ctx, x.shape(), DType::F32),
        mean: Tensor::empty(ctx, row_shape, DType::F32),
        rstd: Tensor::empty(ctx, row_shape, DType::F32),
    };
    if rows == 0 || n == 0 {
        return Ok(out);
    }
    let variant = LAYERNORM.choose(
        ctx,
        &name,
        variant,
        |_| true,
        || RowVariant::pick(ctx, rows, n),
    )?;
    variant.check(ctx, &name)?;
    let wg = variant.workgroup_size(ctx.kind);
    let (kernel, groups) = match variant {
        RowVariant::Lanes => {
            // Rows of a multiple of 4 are 16-byte aligned: read them as vec4s.
            let kernel = if n.is_multiple_of(4) {
                &LANES_VEC4
            } else {
                &LANES
            };
            (kernel, grid_1d((rows as u32).div_ceil(wg)))
        }
        RowVariant::Rows => (&ROWS, grid_1d(rows as u32)),
        RowVariant::RowsSubgroup => (&ROWS_SUBGROUP, grid_1d(rows as u32)),
    };
    // Every binding must be bound: a one-vec4 dummy stands in for a missing
    // weight or bias (the kernel does not read it).
    let dummy = Tensor::empty(ctx, &[4], DType::F32);
    let params = LayerNormParams {
        rows: rows as u32,
        n: n as u32,
        has_weight: weight.is_some() as u32,
        has_bias: bias.is_some() as u32,
        eps,
        ..Default::default()
    };
    ctx.launch(kernel)
        .label(&name)
        .constants(&[("WG", wg as f64)])
        .params(&params)
        .bind(&[
            x.buffer(),
            out.y.buffer(),
            out.mean.buffer(),
            out.rstd.buffer(),
            weight.unwrap_or(&dummy).buffer(),
            bias.unwrap_or(&dummy).buffer(),
        ])
        .grid(groups)?;
    Ok(out)
}

/// `latentact kernel run layer_norm` (registered in the op table, src/op_table.rs).
pub const LAYER_NORM_OP: KernelOp = KernelOp {
    name: "layer_norm",
    about: "y = layer_norm(x) over the last axis (biased variance), also mean and rstd per row; inputs x, optional weight, bias [n]; attr eps (default 1e-5)",
    run: |inp, attrs| {
        let out = layer_norm(
            inp.get("layer_norm", "x")?,
            inp.opt("weight"),
            inp.opt("bias"),
            attrs.f32_or("eps", DEFAULT_EPS)?,
        )?;
        Ok(vec![
            ("y".into(), out.y),
            ("mean".into(), out.mean),
            ("rstd".into(), out.rstd),
        ])
    },
};

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(ctx: &std::sync::Arc<Context>) -> Result<Vec<crate::ops::BenchCase>> {
    use crate::ops::BenchCase;
    // Transformer activations of the paper preset: 960 clips x T = 30
    // tokens of width D = 512.
    let shape = [960 * 30, 512];
    let data: Vec<f32> = (0..shape[0] * shape[1])
        .map(|i| ((i * 7919) % 1000) as f32 * 0.002 - 1.0)
        .collect();
    let x = Tensor::from_slice(ctx, &data, &shape)?;
    let w = Tensor::full(ctx, 1.5, &[shape[1]]);
    let b = Tensor::full(ctx, 0.25, &[shape[1]]);
    Ok(vec![BenchCase {
        name: "layernorm".into(),
        shape: shape.to_vec(),
        // sum, centre+square+sum, centre, scale, weight, bias per element.
        flops: Some(8.0 * (shape[0] * shape[1]) as f64),
        // Read x, write y.
        bytes: Some(8.0 * (shape[0] * shape[1]) as f64),
        run: Box::new(move || layer_norm(&x, Some(&w), Some(&b), DEFAULT_EPS).map(|_| ())),
    }])
}
