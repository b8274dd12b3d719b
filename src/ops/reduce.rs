//! Launchers for `kernels/reduce.wgsl` and `kernels/reduce_subgroup.wgsl`:
//! sum, mean and max (optionally with argmax) over one axis of any tensor.
//!
//! The tensor is viewed as [outer, n, inner] around the reduced axis. A
//! strided axis (inner > 1) always runs one invocation per output; the
//! innermost axis picks per adapter between that and one workgroup per row
//! (see `RowVariant::pick`), unless the context forces a [`REDUCE`] variant.

use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("reduce.wgsl");
const SOURCE_SUBGROUP: Source = crate::kernel_source!("reduce_subgroup.wgsl");

crate::params! {
    /// Parameters of the reductions (`kernels/common/reduce_bindings.wgsl`).
    pub(crate) struct ReduceParams = Params {
        outer: u32,
        n: u32,
        inner: u32,
        // 0 sum, 1 mean, 2 max
        op: u32,
        // non-zero: also write the argmax into `index` (max only)
        write_index: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
}

const LANES_VEC4: Kernel<ReduceParams> = Kernel::new(SOURCE, "reduce_lanes_vec4");
const STRIDED_VEC4: Kernel<ReduceParams> = Kernel::new(SOURCE, "reduce_strided_vec4");
const LANES: Kernel<ReduceParams> = Kernel::new(SOURCE, "reduce_lanes");
const ROWS: Kernel<ReduceParams> = Kernel::new(SOURCE, "reduce_rows");
const ROWS_SUBGROUP: Kernel<ReduceParams> = Kernel::new(SOURCE_SUBGROUP, "reduce_rows_subgroup");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    LANES_VEC4.info(),
    STRIDED_VEC4.info(),
    LANES.info(),
    ROWS.info(),
    ROWS_SUBGROUP.info(),
];

/// How a reduction combines the elements along its axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    /// Their sum.
    Sum,
    /// Their mean.
    Mean,
    /// Their maximum.
    Max,
}

impl ReduceOp {
    fn code(self) -> u32 {
        match self {
            ReduceOp::Sum => 0,
            ReduceOp::Mean => 1,
            ReduceOp::Max => 2,
        }
    }
    fn name(self) -> &'static str {
        match self {
            ReduceOp::Sum => "sum",
            ReduceOp::Mean => "mean",
            ReduceOp::Max => "max",
        }
    }
}

/// How a row-wise kernel (reductions, softmax, layer norm) maps rows onto
/// invocations; `None` in the `*_with` launchers lets the adapter decide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowVariant {
    /// One invocation per output, serial loop over the axis (any axis).
    Lanes,
    /// One workgroup per row, tree in workgroup memory (innermost axis only).
    Rows,
    /// One workgroup per row with subgroup reductions (innermost axis only;
    /// needs `ctx.has_subgroups()`).
    RowsSubgroup,
}

/// The reductions' family (`LATENTACT_VARIANT=reduce=rows`).
pub const REDUCE: Family<RowVariant> = Family::new("reduce");

impl KernelVariant for RowVariant {
    fn all() -> &'static [RowVariant] {
        &[
            RowVariant::Lanes,
            RowVariant::Rows,
            RowVariant::RowsSubgroup,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            RowVariant::Lanes => "lanes",
            RowVariant::Rows => "rows",
            RowVariant::RowsSubgroup => "subgroup",
        }
    }

    /// The subgroup one needs subgroup operations.
    fn is_supported(self, ctx: &Context) -> bool {
        self != RowVariant::RowsSubgroup || ctx.has_subgroups()
    }
}

impl RowVariant {
    /// For `rows` contiguous rows of length `n`: a row per invocation when
    /// rows are short or many enough to keep every lane busy, otherwise a
    /// workgroup per row (with subgroups where the adapter has them).
    pub fn pick(ctx: &Context, rows: usize, n: usize) -> RowVariant {
        let row_wise = match ctx.kind {
            // llvmpipe runs a workgroup on one thread and a row per lane
            // is faster as soon as a few dozen rows fill the lanes (measured:
            // [64, 16384] lanes 2.3 ms vs rows 3.0; [1, 2^20] 9.6 vs 3.2).
            AdapterKind::Cpu => rows < 32 && n >= 1024,
            AdapterKind::Gpu => n >= 64,
        };
        if !row_wise {
            RowVariant::Lanes
        } else if ctx.has_subgroups() {
            RowVariant::RowsSubgroup
        } else {
            RowVariant::Rows
        }
    }

    /// Workgroup size of the kernels of this variant: 64 on lavapipe (eight
    /// 8-wide SIMD vectors per workgroup); on GPUs 128 lanes, or 256
    /// invocations per row.
    pub fn workgroup_size(self, kind: AdapterKind) -> u32 {
        match (self, kind) {
            (_, AdapterKind::Cpu) => 64,
            (RowVariant::Lanes, AdapterKind::Gpu) => 128,
            (_, AdapterKind::Gpu) => 256,
        }
    }

    /// Every variant this adapter can run (tests run them all).
    pub fn available(ctx: &Context) -> Vec<RowVariant> {
        RowVariant::all()
            .iter()
            .copied()
            .filter(|v| v.is_supported(ctx))
            .collect()
    }

    /// Errors for a forced variant the adapter cannot run.
    pub fn check(self, ctx: &Context, op: &str) -> Result<()> {
        if self == RowVariant::RowsSubgroup && !ctx.has_subgroups() {
            return Err(shape_err(op, "the adapter has no subgroup support"));
        }
        Ok(())
    }
}

/// `axis` counted from the end when negative, checked against the rank.
pub(crate) fn resolve_axis(op: &str, shape: &[usize], axis: isize) -> Result<usize> {
    let rank = shape.len() as isize;
    let a = if axis < 0 { axis + rank } else { axis };
    if a < 0 || a >= rank {
        return Err(shape_err(
            op,
            format!("axis {axis} is out of range for x {shape:?} (rank {rank})"),
        ));
    }
    Ok(a as usize)
}

fn reduced_shape(shape: &[usize], axis: usize, keepdim: bool) -> Vec<usize> {
    let mut out = shape.to_vec();
    if keepdim {
        out[axis] = 1;
    } else {
        out.remove(axis);
    }
    out
}

/// Reduces `x` over `axis` (negative counts from the end). With `keepdim`
/// the axis stays as size 1, else it is removed.
pub fn reduce(x: &Tensor, axis: isize, op: ReduceOp, keepdim: bool) -> Result<Tensor> {
    Ok(reduce_with(x, axis, op, keepdim, false, None)?.0)
}

/// The sum over `axis` (negative counts from the end).
pub fn sum(x: &Tensor, axis: isize, keepdim: bool) -> Result<Tensor> {
    reduce(x, axis, ReduceOp::Sum, keepdim)
}

/// The mean over `axis` (negative counts from the end).
pub fn mean(x: &Tensor, axis: isize, keepdim: bool) -> Result<Tensor> {
    reduce(x, axis, ReduceOp::Mean, keepdim)
}

/// The maximum over `axis` (negative counts from the end).
pub fn max(x: &Tensor, axis: isize, keepdim: bool) -> Result<Tensor> {
    reduce(x, axis, ReduceOp::Max, keepdim)
}

/// Max over `axis` and the (u32) index of the first maximum along it, both
/// of the reduced shape. The index is what a max backward scatters into.
pub fn max_with_index(x: &Tensor, axis: isize, keepdim: bool) -> Result<(Tensor, Tensor)> {
    let (values, index) = reduce_with(x, axis, ReduceOp::Max, keepdim, true, None)?;
    Ok((values, index.expect("requested")))
}

/// The general entry: `want_index` (max only) also returns the argmax;
/// `variant` forces a kernel (tests and benches), `None` picks per adapter.
pub fn reduce_with(
    x: &Tensor,
    axis: isize,
    op: ReduceOp,
    keepdim: bool,
    want_index: bool,
    variant: Option<RowVariant>,
) -> Result<(Tensor, Option<Tensor>)> {
    let name = format!("{} axis {axis} of {:?}", op.name(), x.shape());
    x.expect_dtype(&name, "x", DType::F32)?;
    let shape = x.shape();
    let axis = resolve_axis(&name, shape, axis)?;
    if want_index && op != ReduceOp::Max {
        return Err(shape_err(&name, "only max returns an index"));
    }
    let outer: usize = shape[..axis].iter().product();
    let n = shape[axis];
    let inner: usize = shape[axis + 1..].iter().product();
    if n == 0 && op == ReduceOp::Max {
        return Err(shape_err(&name, "max over an empty axis"));
    }
    let ctx = x.ctx();
    // A strided axis always runs a lane per output.
    let variant = REDUCE.choose(
        ctx,
        &name,
        variant,
        |v| v == RowVariant::Lanes || inner == 1,
        || {
            if inner > 1 {
                RowVariant::Lanes
            } else {
                RowVariant::pick(ctx, outer, n)
            }
        },
    )?;
    if variant != RowVariant::Lanes && inner != 1 {
        return Err(shape_err(
            &name,
            format!("{variant:?} reduces the innermost axis only (inner size {inner})"),
        ));
    }
    variant.check(ctx, &name)?;
    let out_shape = reduced_shape(shape, axis, keepdim);
    let out = Tensor::empty(ctx, &out_shape, DType::F32);
    let index = if want_index {
        Tensor::empty(ctx, &out_shape, DType::U32)
    } else {
        Tensor::empty(ctx, &[1], DType::U32)
    };
    let wg = variant.workgroup_size(ctx.kind);
    let params = ReduceParams {
        outer: outer as u32,
        n: n as u32,
        inner: inner as u32,
        op: op.code(),
        write_index: want_index as u32,
        ..Default::default()
    };
    let (kernel, groups) = match variant {
        RowVariant::Lanes => {
            // Contiguous rows of a multiple of 4 are 16-byte aligned, and
            // so are groups of 4 inner positions when inner is.
            let (kernel, lanes) = if inner == 1 && n.is_multiple_of(4) {
                (&LANES_VEC4, outer)
            } else if inner.is_multiple_of(4) {
                (&STRIDED_VEC4, outer * inner / 4)
            } else {
                (&LANES, outer * inner)
            };
            (kernel, grid_1d((lanes as u32).div_ceil(wg)))
        }
        RowVariant::Rows => (&ROWS, grid_1d(outer as u32)),
        RowVariant::RowsSubgroup => (&ROWS_SUBGROUP, grid_1d(outer as u32)),
    };
    ctx.launch(kernel)
        .label(&name)
        .constants(&[("WG", wg as f64)])
        .params(&params)
        .bind(&[x.buffer(), out.buffer(), index.buffer()])
        .grid(groups)?;
    Ok((out, want_index.then_some(index)))
}

/// `kernel run` of the reduce ops: x, attrs axis and keepdim.
fn run_reduce(op: ReduceOp, inp: &Inputs, attrs: &Attrs) -> Result<Vec<(String, Tensor)>> {
    let x = inp.get(op.name(), "x")?;
    let axis = attrs.i64_or("axis", -1)? as isize;
    let keepdim = attrs.bool("keepdim")?;
    if op == ReduceOp::Max {
        let (y, index) = max_with_index(x, axis, keepdim)?;
        Ok(vec![("y".into(), y), ("index".into(), index)])
    } else {
        Ok(vec![("y".into(), reduce(x, axis, op, keepdim)?)])
    }
}

/// `latentact kernel run sum` (registered in the op table, src/op_table.rs).
pub const SUM_OP: KernelOp = KernelOp {
    name: "sum",
    about: "y = sum of x over one axis; inputs x; attrs axis (default -1), keepdim",
    run: |inp, attrs| run_reduce(ReduceOp::Sum, inp, attrs),
};

/// `latentact kernel run mean` (registered in the op table, src/op_table.rs).
pub const MEAN_OP: KernelOp = KernelOp {
    name: "mean",
    about: "y = mean of x over one axis; inputs x; attrs axis (default -1), keepdim",
    run: |inp, attrs| run_reduce(ReduceOp::Mean, inp, attrs),
};

/// `latentact kernel run max` (registered in the op table, src/op_table.rs).
pub const MAX_OP: KernelOp = KernelOp {
    name: "max",
    about: "y = max of x over one axis, index = first argmax (u32); inputs x; attrs axis (default -1), keepdim",
    run: |inp, attrs| run_reduce(ReduceOp::Max, inp, attrs),
};

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(ctx: &std::sync::Arc<Context>) -> Result<Vec<crate::ops::BenchCase>> {
    use crate::ops::BenchCase;
    // The reductions of a training step: per-row sums over a [tokens, width]
    // activation, and a column sum (bias gradient) over the same tensor.
    let rows = [960 * 30 / 8, 512];
    let x = Tensor::full(ctx, 0.5, &rows);
    let n = (rows[0] * rows[1]) as f64;
    let (a, b, c) = (x.clone(), x.clone(), x);
    Ok(vec![
        BenchCase {
            name: "reduce/sum".into(),
            shape: rows.to_vec(),
            flops: Some(n),
            // Read every element once (the outputs are small).
            bytes: Some(4.0 * n),
            run: Box::new(move || sum(&a, -1, false).map(|_| ())),
        },
        BenchCase {
            name: "reduce/sum_axis0".into(),
            shape: rows.to_vec(),
            flops: Some(n),
            // Read every element once (the outputs are small).
            bytes: Some(4.0 * n),
            run: Box::new(move || sum(&b, 0, false).map(|_| ())),
        },
        BenchCase {
            name: "reduce/max_index".into(),
            shape: rows.to_vec(),
            flops: Some(n),
            // Read every element once (the outputs are small).
            bytes: Some(4.0 * n),
            run: Box::new(move || max_with_index(&c, -1, false).map(|_| ())),
        },
    ])
}
