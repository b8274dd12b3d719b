//! Launchers for `kernels/softmax.wgsl` and `kernels/softmax_subgroup.wgsl`:
//! softmax and log_softmax over the last axis, any row length.
//!
//! The output is all a backward needs (dx = y * (dy - sum(dy * y)) for
//! softmax, dx = dy - exp(y) * sum(dy) for log_softmax), so nothing else is
//! saved.

use crate::ops::reduce::RowVariant;
use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::Family;
use crate::runtime::{grid_1d, Context, DType, Result, Tensor};

/// The softmax and log_softmax family (`LATENTACT_VARIANT=softmax=rows`), the row kernels of
/// [`RowVariant`].
pub const SOFTMAX: Family<RowVariant> = Family::new("softmax");

const SOURCE: Source = crate::kernel_source!("softmax.wgsl");
const SOURCE_SUBGROUP: Source = crate::kernel_source!("softmax_subgroup.wgsl");

crate::params! {
    /// Parameters of the forward kernels (`kernels/common/softmax_bindings.wgsl`).
    pub(crate) struct SoftmaxParams = Params {
        rows: u32,
        n: u32,
        // non-zero: log_softmax
        log: u32,
        _pad: u32,
    }
}

const LANES_VEC4: Kernel<SoftmaxParams> = Kernel::new(SOURCE, "softmax_lanes_vec4");
const LANES: Kernel<SoftmaxParams> = Kernel::new(SOURCE, "softmax_lanes");
const ROWS: Kernel<SoftmaxParams> = Kernel::new(SOURCE, "softmax_rows");
const ROWS_SUBGROUP: Kernel<SoftmaxParams> = Kernel::new(SOURCE_SUBGROUP, "softmax_rows_subgroup");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    LANES_VEC4.info(),
    LANES.info(),
    ROWS.info(),
    ROWS_SUBGROUP.info(),
];

/// softmax over the last axis of `x` (any rank >= 1).
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    softmax_with(x, false, None)
}

/// log_softmax over the last axis of `x` (any rank >= 1).
pub fn log_softmax(x: &Tensor) -> Result<Tensor> {
    softmax_with(x, true, None)
}

/// `log` selects log_softmax; `variant` forces a kernel (tests, benches).
pub fn softmax_with(x: &Tensor, log: bool, variant: Option<RowVariant>) -> Result<Tensor> {
    let op = if log { "log_softmax" } else { "softmax" };
    let name = format!("{op} {:?}", x.shape());
    x.expect_dtype(&name, "x", DType::F32)?;
    if x.rank() == 0 {
        return Err(crate::runtime::shape_err(
            &name,
            "x must have at least one axis",
        ));
    }
    let ctx = x.ctx();
    let n = x.dim(-1);
    let rows = x.numel().checked_div(n).unwrap_or(0);
    let y = Tensor::empty(ctx, x.shape(), DType::F32);
    if rows == 0 {
        return Ok(y);
    }
    let variant = SOFTMAX.choose(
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
    ctx.launch(kernel)
        .label(&name)
        .constants(&[("WG", wg as f64)])
        .params(&SoftmaxParams {
            rows: rows as u32,
            n: n as u32,
            log: log as u32,
            _pad: 0,
        })
        .bind(&[x.buffer(), y.buffer()])
        .grid(groups)?;
    Ok(y)
}

/// `latentact kernel run softmax` (registered in the op table, src/op_table.rs).
pub const SOFTMAX_OP: KernelOp = KernelOp {
    name: "softmax",
    about: "y = softmax(x, dim=axis); inputs x; attr axis=-1 (negative counts from the end)",
    run: |inp, attrs| {
        let x = inp.get("softmax", "x")?;
        let axis = attrs.axis_or("softmax", "axis", -1, x.shape())?;
        Ok(vec![("y".into(), along_axis(x, axis, softmax)?)])
    },
};

/// `latentact kernel run log_softmax` (registered in the op table, src/op_table.rs).
pub const LOG_SOFTMAX_OP: KernelOp = KernelOp {
    name: "log_softmax",
    about: "y = log_softmax(x, dim=axis); inputs x; attr axis=-1 (negative counts from the end)",
    run: |inp, attrs| {
        let x = inp.get("log_softmax", "x")?;
        let axis = attrs.axis_or("log_softmax", "axis", -1, x.shape())?;
        Ok(vec![("y".into(), along_axis(x, axis, log_softmax)?)])
    },
};

/// `f` (a last-axis op) applied along `axis`: the axis is swapped to the end
/// and back (no copies when it already is the last).
pub fn along_axis(
    x: &Tensor,
    axis: usize,
    f: impl Fn(&Tensor) -> Result<Tensor>,
) -> Result<Tensor> {
    let last = x.rank().saturating_sub(1);
    if axis == last {
        return f(x);
    }
    let moved = crate::ops::shape::transpose(x, axis, last)?;
    crate::ops::shape::transpose(&f(&moved)?, axis, last)
}

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(ctx: &std::sync::Arc<Context>) -> Result<Vec<crate::ops::BenchCase>> {
    use crate::ops::BenchCase;
    // Indexer-sized logits: 4096 rows over 512 classes.
    let shape = [4096, 512];
    let x = Tensor::from_slice(
        ctx,
        &(0..4096 * 512)
            .map(|i| ((i * 7919) % 1000) as f32 * 0.01)
            .collect::<Vec<_>>(),
        &shape,
    )?;
    // max, exp, sum, exp, mul per element.
    let flops = Some(5.0 * (shape[0] * shape[1]) as f64);
    // Read x, write y.
    let bytes = Some(8.0 * (shape[0] * shape[1]) as f64);
    let lx = x.clone();
    Ok(vec![
        BenchCase {
            name: "softmax".into(),
            shape: shape.to_vec(),
            flops,
            bytes,
            run: Box::new(move || softmax(&x).map(|_| ())),
        },
        BenchCase {
            name: "log_softmax".into(),
            shape: shape.to_vec(),
            flops,
            bytes,
            run: Box::new(move || log_softmax(&lx).map(|_| ())),
        },
    ])
}
