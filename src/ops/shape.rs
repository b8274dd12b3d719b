//! Launchers for `kernels/shape.wgsl`: slice, permute/transpose, repeat and
//! concat as strided copies, and gather / index_select / embedding.
//!
//! All of them work on f32 and u32 tensors (the kernels copy 32-bit words).
//! Tensors are contiguous row-major, so each op is described as a copy plan:
//! a domain walked in row-major order, the input offset of each domain
//! coordinate (strides, a base, and a modulus for repeat) and its output
//! offset. Plans are simplified (unit axes dropped, axes contiguous on both
//! sides merged) before launch; a plan that ends up one contiguous run becomes
//! a plain buffer copy.

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, numel, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("shape.wgsl");
pub(crate) const GATHER_BACKWARD_SOURCE: Source = crate::kernel_source!("gather_backward.wgsl");

/// Axes the strided-copy kernel's uniform has room for (after merging).
pub const MAX_RANK: usize = 8;

/// `strided_copy_grid`'s workgroup width (`@workgroup_size` in shape.wgsl).
const GRID_WIDTH: usize = 64;

/// The shortest innermost axis (in words, or vectors for the vec4 kernel)
/// that takes the grid kernel: a quarter of its workgroup.
const GRID_MIN_ROW: usize = 16;

crate::params! {
    /// Parameters of the strided copies (`kernels/shape.wgsl`).
    pub(crate) struct CopyParams = Params {
        n: u32,
        rank: u32,
        in_base: u32,
        out_base: u32,
        // Domain shape, input coordinate modulus, input strides and output
        // strides, innermost axis last, padded to 8 axes.
        dims: [u32; MAX_RANK],
        in_mod: [u32; MAX_RANK],
        in_strides: [u32; MAX_RANK],
        out_strides: [u32; MAX_RANK],
    }
}

crate::params! {
    /// Parameters of `gather` (`kernels/shape.wgsl`).
    pub(crate) struct GatherParams = GatherParams {
        n: u32,
        // Number of indices, size of the gathered axis, product of the axes after it.
        k: u32,
        axis_len: u32,
        inner: u32,
    }
}

crate::params! {
    /// Parameters of `gather_elements` (`kernels/shape.wgsl`).
    pub(crate) struct GatherElementsParams = ElementsParams {
        n: u32,
        rank: u32,
        axis: u32,
        // Size of the gathered axis of x.
        axis_len: u32,
        // Shape of the index (and output), and x's element strides, padded to 8 axes.
        idx_shape: [u32; MAX_RANK],
        x_strides: [u32; MAX_RANK],
    }
}

crate::params! {
    /// Parameters of `scatter_add_elements` (`kernels/gather_backward.wgsl`).
    pub(crate) struct ScatterElementsParams = ElementsParams {
        n: u32,
        rank: u32,
        axis: u32,
        pad: u32,
        x_shape: [u32; MAX_RANK],
        idx_shape: [u32; MAX_RANK],
        idx_strides: [u32; MAX_RANK],
    }
}

const STRIDED_COPY: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy");
const STRIDED_COPY4: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy4");
const STRIDED_COPY_GRID: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy_grid");
const STRIDED_COPY4_GRID: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy4_grid");
const STRIDED_COPY_GRID4: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy_grid4");
const STRIDED_COPY4_GRID4: Kernel<CopyParams> = Kernel::new(SOURCE, "strided_copy4_grid4");
const GATHER: Kernel<GatherParams> = Kernel::new(SOURCE, "gather");
const GATHER_ELEMENTS: Kernel<GatherElementsParams> = Kernel::new(SOURCE, "gather_elements");
const SCATTER_ADD_ELEMENTS: Kernel<ScatterElementsParams> =
    Kernel::new(GATHER_BACKWARD_SOURCE, "scatter_add_elements");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    STRIDED_COPY.info(),
    STRIDED_COPY4.info(),
    STRIDED_COPY_GRID.info(),
    STRIDED_COPY4_GRID.info(),
    STRIDED_COPY_GRID4.info(),
    STRIDED_COPY4_GRID4.info(),
    GATHER.info(),
    GATHER_ELEMENTS.info(),
    SCATTER_ADD_ELEMENTS.info(),
];

/// Row-major element strides of `shape`.
fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut strides = vec![1; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        strides[d] = strides[d + 1] * shape[d + 1];
    }
    strides
}

/// One strided copy: for every coordinate c of `dims` (row-major order),
/// `out[out_base + sum(c*out_strides)] = in[in_base + sum((c % in_mod)*in_strides)]`.
#[derive(Clone, Debug, PartialEq)]
struct CopyPlan {
    dims: Vec<usize>,
    in_mod: Vec<usize>,
    in_strides: Vec<usize>,
    out_strides: Vec<usize>,
    in_base: usize,
    out_base: usize,
}

impl CopyPlan {
    /// A plan whose output is the contiguous tensor of shape `dims`.
    fn into_contiguous(dims: Vec<usize>, in_strides: Vec<usize>, in_base: usize) -> CopyPlan {
        CopyPlan {
            in_mod: dims.clone(),
            out_strides: contiguous_strides(&dims),
            dims,
            in_strides,
            in_base,
            out_base: 0,
        }
    }

    fn numel(&self) -> usize {
        numel(&self.dims)
    }

    /// Drops unit axes and merges neighbours that are contiguous on both
    /// sides and not wrapped, so the kernel does fewer divisions.
    fn simplified(&self) -> CopyPlan {
        let mut out = CopyPlan {
            dims: vec![],
            in_mod: vec![],
            in_strides: vec![],
            out_strides: vec![],
            in_base: self.in_base,
            out_base: self.out_base,
        };
        for d in 0..self.dims.len() {
            if self.dims[d] == 1 {
                continue;
            }
            let (dim, m, si, so) = (
                self.dims[d],
                self.in_mod[d],
                self.in_strides[d],
                self.out_strides[d],
            );
            if let Some(last) = out.dims.len().checked_sub(1) {
                let mergeable = out.in_mod[last] == out.dims[last]
                    && m == dim
                    && out.in_strides[last] == si * dim
                    && out.out_strides[last] == so * dim;
                if mergeable {
                    out.dims[last] *= dim;
                    out.in_mod[last] = out.dims[last];
                    out.in_strides[last] = si;
                    out.out_strides[last] = so;
                    continue;
                }
            }
            out.dims.push(dim);
            out.in_mod.push(m);
            out.in_strides.push(si);
            out.out_strides.push(so);
        }
        out
    }

    /// The same plan over 4-word vectors, when every access is 16-byte aligned
    /// and the innermost axis is a contiguous run of whole vectors.
    fn vectorised(&self) -> Option<CopyPlan> {
        let last = self.dims.len().checked_sub(1)?;
        let ok = self.dims[last].is_multiple_of(4)
            && self.in_mod[last] == self.dims[last]
            && self.in_strides[last] == 1
            && self.out_strides[last] == 1
            && self.in_base.is_multiple_of(4)
            && self.out_base.is_multiple_of(4)
            && self.in_strides[..last].iter().all(|s| s.is_multiple_of(4))
            && self.out_strides[..last].iter().all(|s| s.is_multiple_of(4));
        if !ok {
            return None;
        }
        let mut v = self.clone();
        v.dims[last] /= 4;
        v.in_mod[last] /= 4;
        for d in 0..last {
            v.in_strides[d] /= 4;
            v.out_strides[d] /= 4;
        }
        v.in_base /= 4;
        v.out_base /= 4;
        Some(v)
    }

    /// This plan as the grid kernels walk it, and their workgroups, where
    /// one applies: `strided_copy_grid` (x the innermost axis, padded with
    /// unit axes in front to exactly 3) takes plans of up to 3 axes,
    /// `strided_copy_grid4` (x the last two axes) plans of 4. Each wants at
    /// least `GRID_MIN_ROW` elements along x (shorter rows would leave most
    /// of a 64-wide workgroup idle) and a grid within `max_per_dimension`.
    /// The bool says which: true for `strided_copy_grid4`.
    fn grid(&self, max_per_dimension: u32) -> Option<(CopyPlan, [u32; 3], bool)> {
        let rank = self.dims.len();
        if rank == 0 || rank > 4 {
            return None;
        }
        let pad = 3usize.saturating_sub(rank);
        let front = |v: &[usize], fill: usize| [vec![fill; pad], v.to_vec()].concat();
        let plan = CopyPlan {
            dims: front(&self.dims, 1),
            in_mod: front(&self.in_mod, 1),
            in_strides: front(&self.in_strides, 0),
            out_strides: front(&self.out_strides, 0),
            in_base: self.in_base,
            out_base: self.out_base,
        };
        let d = &plan.dims;
        let (row, four) = if rank == 4 {
            (d[2] * d[3], true)
        } else {
            (d[2], false)
        };
        if row < GRID_MIN_ROW {
            return None;
        }
        let grid = [row.div_ceil(GRID_WIDTH), d[1], d[0]];
        grid.iter()
            .all(|&g| g <= max_per_dimension as usize)
            .then(|| (plan, grid.map(|g| g as u32), four))
    }

    fn params(&self) -> CopyParams {
        CopyParams {
            n: self.numel() as u32,
            rank: self.dims.len() as u32,
            in_base: self.in_base as u32,
            out_base: self.out_base as u32,
            dims: padded_with(&self.dims, 1),
            in_mod: padded_with(&self.in_mod, 1),
            in_strides: padded_with(&self.in_strides, 0),
            out_strides: padded_with(&self.out_strides, 0),
        }
    }
}

/// Records the copy `plan` from `src` into `dst` (both 32-bit tensors).
fn run_copy(label: &str, src: &Tensor, dst: &Tensor, plan: &CopyPlan) -> Result<()> {
    let n = plan.numel();
    if n == 0 {
        return Ok(());
    }
    if n > u32::MAX as usize || src.numel() > u32::MAX as usize || dst.numel() > u32::MAX as usize {
        return Err(shape_err(
            label,
            "tensors beyond 2^32 elements are not supported",
        ));
    }
    let plan = plan.simplified();
    let ctx = src.ctx();
    let contiguous_run = plan.dims.is_empty()
        || (plan.dims.len() == 1
            && plan.in_mod[0] == plan.dims[0]
            && plan.in_strides[0] == 1
            && plan.out_strides[0] == 1);
    if contiguous_run {
        ctx.copy(
            src.buffer(),
            plan.in_base as u64 * 4,
            dst.buffer(),
            plan.out_base as u64 * 4,
            n as u64 * 4,
        );
        return Ok(());
    }
    if plan.dims.len() > MAX_RANK {
        return Err(shape_err(
            label,
            format!(
                "the copy needs {} axes after merging contiguous ones; the kernel has {MAX_RANK}",
                plan.dims.len()
            ),
        ));
    }
    let (plan, vector) = match plan.vectorised() {
        Some(v) => (v, true),
        None => (plan, false),
    };
    if let Some((plan, grid, four)) = plan.grid(ctx.limits.max_compute_workgroups_per_dimension) {
        let kernel = match (vector, four) {
            (false, false) => &STRIDED_COPY_GRID,
            (true, false) => &STRIDED_COPY4_GRID,
            (false, true) => &STRIDED_COPY_GRID4,
            (true, true) => &STRIDED_COPY4_GRID4,
        };
        return ctx
            .launch(kernel)
            .label(label)
            .params(&plan.params())
            .bind(&[src.buffer(), dst.buffer()])
            .grid(grid);
    }
    let kernel = if vector {
        &STRIDED_COPY4
    } else {
        &STRIDED_COPY
    };
    let groups = (plan.numel() as u32).div_ceil(256);
    ctx.launch(kernel)
        .label(label)
        .params(&plan.params())
        .bind(&[src.buffer(), dst.buffer()])
        .grid(grid_1d(groups))
}

fn check_axis(op: &str, shape: &[usize], axis: usize) -> Result<()> {
    if axis >= shape.len() {
        return Err(shape_err(
            op,
            format!(
                "axis {axis} is out of range for x {shape:?} (rank {})",
                shape.len()
            ),
        ));
    }
    Ok(())
}

/// Copies `x` with its axes reordered: output axis i is input axis `perm[i]`
/// (torch.permute).
pub fn permute(x: &Tensor, perm: &[usize]) -> Result<Tensor> {
    let shape = x.shape();
    let label = format!("permute {shape:?} by {perm:?}");
    let mut seen = vec![false; shape.len()];
    let valid = perm.len() == shape.len()
        && perm
            .iter()
            .all(|&a| a < shape.len() && !std::mem::replace(&mut seen[a], true));
    if !valid {
        return Err(shape_err(
            &label,
            format!(
                "perm {perm:?} is not a permutation of the {} axes of x {shape:?}",
                shape.len()
            ),
        ));
    }
    if shape.len() > MAX_RANK {
        return Err(shape_err(
            &label,
            format!("rank {} exceeds {MAX_RANK}", shape.len()),
        ));
    }
    let in_strides = contiguous_strides(shape);
    let out_shape: Vec<usize> = perm.iter().map(|&a| shape[a]).collect();
    let strides: Vec<usize> = perm.iter().map(|&a| in_strides[a]).collect();
    let out = Tensor::empty(x.ctx(), &out_shape, x.dtype());
    run_copy(
        &label,
        x,
        &out,
        &CopyPlan::into_contiguous(out_shape.clone(), strides, 0),
    )?;
    Ok(out)
}

/// Swaps two axes (torch.transpose).
pub fn transpose(x: &Tensor, dim0: usize, dim1: usize) -> Result<Tensor> {
    let label = format!("transpose {:?} axes {dim0},{dim1}", x.shape());
    check_axis(&label, x.shape(), dim0)?;
    check_axis(&label, x.shape(), dim1)?;
    let mut perm: Vec<usize> = (0..x.rank()).collect();
    perm.swap(dim0, dim1);
    permute(x, &perm)
}

/// `x[.., start..end, ..]` along `axis` (step 1), as a new tensor.
pub fn slice(x: &Tensor, axis: usize, start: usize, end: usize) -> Result<Tensor> {
    slice_step(x, axis, start, end, 1)
}

/// Length of `start..end` taken every `step`-th element: ceil((end - start) / step).
pub fn stepped_len(start: usize, end: usize, step: usize) -> usize {
    end.saturating_sub(start).div_ceil(step.max(1))
}

fn check_slice(
    label: &str,
    shape: &[usize],
    axis: usize,
    start: usize,
    end: usize,
    step: usize,
) -> Result<()> {
    check_axis(label, shape, axis)?;
    if start > end || end > shape[axis] {
        return Err(shape_err(
            label,
            format!(
                "range {start}..{end} is not within 0..{} of axis {axis} of x {shape:?}",
                shape[axis]
            ),
        ));
    }
    if step == 0 {
        return Err(shape_err(label, "slice step must be positive, got 0"));
    }
    Ok(())
}

/// `x[.., start:end:step, ..]` along `axis` (PyTorch's basic slicing with a
/// positive step): elements start, start + step, ... below end.
pub fn slice_step(
    x: &Tensor,
    axis: usize,
    start: usize,
    end: usize,
    step: usize,
) -> Result<Tensor> {
    let shape = x.shape();
    let label = format!("slice {shape:?} axis {axis} {start}:{end}:{step}");
    check_slice(&label, shape, axis, start, end, step)?;
    let outer = numel(&shape[..axis]);
    let inner = numel(&shape[axis + 1..]);
    // A frozen weight (attention's in_proj while sampling) is sliced once
    // per scope: the key is the slice in x's [outer, axis, inner] view.
    let key = [
        crate::runtime::frozen::DERIVED_SLICE,
        axis,
        start,
        end,
        step,
        outer,
        shape[axis],
        inner,
    ];
    x.ctx().derived_from_frozen(x, key, || {
        let len = stepped_len(start, end, step);
        let mut out_shape = shape.to_vec();
        out_shape[axis] = len;
        let out = Tensor::empty(x.ctx(), &out_shape, x.dtype());
        let plan = CopyPlan::into_contiguous(
            vec![outer, len, inner],
            vec![shape[axis] * inner, step * inner, 1],
            start * inner,
        );
        run_copy(&label, x, &out, &plan)?;
        Ok(out)
    })
}

/// The backward of `slice_step`: a zero tensor of `x_shape` with `g` (the
/// slice's shape) written at start, start + step, ... along `axis`.
pub fn slice_step_backward(
    g: &Tensor,
    x_shape: &[usize],
    axis: usize,
    start: usize,
    end: usize,
    step: usize,
) -> Result<Tensor> {
    let label = format!(
        "slice backward x {x_shape:?} axis {axis} {start}:{end}:{step} g {:?}",
        g.shape()
    );
    check_slice(&label, x_shape, axis, start, end, step)?;
    let len = stepped_len(start, end, step);
    let mut want = x_shape.to_vec();
    want[axis] = len;
    if g.shape() != want {
        return Err(shape_err(
            &label,
            format!(
                "the gradient {:?} must have the slice's shape {want:?}",
                g.shape()
            ),
        ));
    }
    let dx = Tensor::zeros(g.ctx(), x_shape);
    let outer = numel(&x_shape[..axis]);
    let inner = numel(&x_shape[axis + 1..]);
    let plan = CopyPlan {
        dims: vec![outer, len, inner],
        in_mod: vec![outer, len, inner],
        in_strides: vec![len * inner, inner, 1],
        out_strides: vec![x_shape[axis] * inner, step * inner, 1],
        in_base: 0,
        out_base: start * inner,
    };
    run_copy(&label, g, &dx, &plan)?;
    Ok(dx)
}

/// PyTorch's slice bounds on an axis of `size`: negative start / end count
/// from the end, then both are clamped into 0..=size (so `x[2:100]` on a
/// size-5 axis is `x[2:5]`, and an empty range is empty, not an error), the
/// end defaulting to the size. The step must be positive.
pub fn python_slice_bounds(
    op: &str,
    size: usize,
    start: i64,
    end: Option<i64>,
    step: i64,
) -> Result<(usize, usize, usize)> {
    if step <= 0 {
        return Err(shape_err(
            op,
            format!("slice step must be positive, got step={step}"),
        ));
    }
    let resolve = |v: i64| -> usize {
        let v = if v < 0 { v + size as i64 } else { v };
        v.clamp(0, size as i64) as usize
    };
    let start = resolve(start);
    let end = resolve(end.unwrap_or(size as i64)).max(start);
    Ok((start, end, step as usize))
}

/// Tiles `x` `repeats[d]` times along each axis (torch.Tensor.repeat): when
/// `repeats` is longer than the rank, `x` gets leading unit axes first.
pub fn repeat(x: &Tensor, repeats: &[usize]) -> Result<Tensor> {
    let shape = x.shape();
    let label = format!("repeat {shape:?} by {repeats:?}");
    if repeats.len() < shape.len() {
        return Err(shape_err(
            &label,
            format!(
                "{} repeat counts given for x {shape:?} of rank {}: need at least one per axis",
                repeats.len(),
                shape.len()
            ),
        ));
    }
    if repeats.len() > MAX_RANK {
        return Err(shape_err(
            &label,
            format!("rank {} exceeds {MAX_RANK}", repeats.len()),
        ));
    }
    let mut in_shape = vec![1; repeats.len() - shape.len()];
    in_shape.extend_from_slice(shape);
    let out_shape: Vec<usize> = in_shape.iter().zip(repeats).map(|(d, r)| d * r).collect();
    let out = Tensor::empty(x.ctx(), &out_shape, x.dtype());
    let mut plan = CopyPlan::into_contiguous(out_shape.clone(), contiguous_strides(&in_shape), 0);
    plan.in_mod = in_shape;
    run_copy(&label, x, &out, &plan)?;
    Ok(out)
}

/// Joins tensors along `axis`; all other axes, the rank and the element type
/// must agree (torch.cat).
pub fn concat(xs: &[&Tensor], axis: usize) -> Result<Tensor> {
    let shapes: Vec<&[usize]> = xs.iter().map(|t| t.shape()).collect();
    let label = format!("concat {shapes:?} axis {axis}");
    let first = xs
        .first()
        .ok_or_else(|| shape_err(&label, "needs at least one input"))?;
    check_axis(&label, first.shape(), axis)?;
    for (i, t) in xs.iter().enumerate() {
        let same = t.rank() == first.rank()
            && t.shape()
                .iter()
                .zip(first.shape())
                .enumerate()
                .all(|(d, (a, b))| d == axis || a == b);
        if !same {
            return Err(shape_err(
                &label,
                format!(
                    "input {i} {:?} does not match input 0 {:?} outside axis {axis}",
                    t.shape(),
                    first.shape()
                ),
            ));
        }
        if t.dtype() != first.dtype() {
            return Err(shape_err(
                &label,
                format!(
                    "input {i} {:?} is {:?} but input 0 is {:?}",
                    t.shape(),
                    t.dtype(),
                    first.dtype()
                ),
            ));
        }
    }
    let shape = first.shape();
    let total: usize = xs.iter().map(|t| t.shape()[axis]).sum();
    let mut out_shape = shape.to_vec();
    out_shape[axis] = total;
    let out = Tensor::empty(first.ctx(), &out_shape, first.dtype());
    let outer = numel(&shape[..axis]);
    let inner = numel(&shape[axis + 1..]);
    let mut offset = 0;
    for t in xs {
        let len = t.shape()[axis];
        let plan = CopyPlan {
            dims: vec![outer, len, inner],
            in_mod: vec![outer, len, inner],
            in_strides: vec![len * inner, inner, 1],
            out_strides: vec![total * inner, inner, 1],
            in_base: 0,
            out_base: offset * inner,
        };
        run_copy(&label, t, &out, &plan)?;
        offset += len;
    }
    Ok(out)
}

/// numpy.take along `axis`: the output is `x.shape[..axis] ++ indices.shape ++
/// x.shape[axis+1..]`. Indices are u32 of any shape. Out-of-range indices
/// cannot be seen on the host here; the kernel clamps them to the last row.
/// Use `gather_host` for indices that come from the host: it checks them.
pub fn gather(x: &Tensor, axis: usize, indices: &Tensor) -> Result<Tensor> {
    let shape = x.shape();
    let label = format!("gather {shape:?} axis {axis} indices {:?}", indices.shape());
    check_axis(&label, shape, axis)?;
    indices.expect_dtype(&label, "indices", DType::U32)?;
    let mut out_shape = shape[..axis].to_vec();
    out_shape.extend_from_slice(indices.shape());
    out_shape.extend_from_slice(&shape[axis + 1..]);
    let out = Tensor::empty(x.ctx(), &out_shape, x.dtype());
    let n = out.numel();
    if n == 0 {
        return Ok(out);
    }
    if shape[axis] == 0 {
        return Err(shape_err(
            &label,
            format!("axis {axis} of x {shape:?} is empty: every index is out of range"),
        ));
    }
    if n > u32::MAX as usize || x.numel() > u32::MAX as usize {
        return Err(shape_err(
            &label,
            "tensors beyond 2^32 elements are not supported",
        ));
    }
    let params = GatherParams {
        n: n as u32,
        k: indices.numel() as u32,
        axis_len: shape[axis] as u32,
        inner: numel(&shape[axis + 1..]) as u32,
    };
    x.ctx()
        .launch(&GATHER)
        .label(&label)
        .params(&params)
        .bind(&[x.buffer(), out.buffer(), indices.buffer()])
        .grid(grid_1d((n as u32).div_ceil(256)))?;
    Ok(out)
}

/// Checks torch.gather's shapes: `index` u32 of x's rank, no longer than x
/// on any axis but `axis`.
pub fn check_gather_elements(op: &str, shape: &[usize], axis: usize, index: &Tensor) -> Result<()> {
    check_axis(op, shape, axis)?;
    index.expect_dtype(op, "index", DType::U32)?;
    let is = index.shape();
    if is.len() != shape.len() {
        return Err(shape_err(
            op,
            format!(
                "index {is:?} must have the rank of x {shape:?} ({})",
                shape.len()
            ),
        ));
    }
    if let Some(d) = (0..shape.len()).find(|&d| d != axis && is[d] > shape[d]) {
        return Err(shape_err(
            op,
            format!(
                "index {is:?} is longer than x {shape:?} on axis {d} (only axis {axis} may differ)"
            ),
        ));
    }
    if index.numel() > 0 && shape[axis] == 0 {
        return Err(shape_err(
            op,
            format!("axis {axis} of x {shape:?} is empty: every index is out of range"),
        ));
    }
    if shape.len() > MAX_RANK {
        return Err(shape_err(
            op,
            format!("rank {} is above {MAX_RANK}", shape.len()),
        ));
    }
    if numel(shape) > u32::MAX as usize || index.numel() > u32::MAX as usize {
        return Err(shape_err(
            op,
            "tensors beyond 2^32 elements are not supported",
        ));
    }
    Ok(())
}

/// `v` padded with 1s to the kernels' `MAX_RANK` axes.
fn padded(v: &[usize]) -> [u32; MAX_RANK] {
    padded_with(v, 1)
}

/// `v` padded with `fill` to the kernels' `MAX_RANK` axes.
fn padded_with(v: &[usize], fill: u32) -> [u32; MAX_RANK] {
    let mut w = [fill; MAX_RANK];
    for (o, &x) in w.iter_mut().zip(v) {
        *o = x as u32;
    }
    w
}

/// torch.gather(x, axis, index) (ONNX GatherElements): `out[c] = x[c with
/// c[axis] = index[c]]`, shaped like `index` (u32, x's rank,
/// `index.shape[d] <= x.shape[d]` off the axis). With index shaped like x off the axis this is
/// torch.take_along_dim(x, index, axis). Out-of-range indices are clamped to
/// the last row on the device; the CLI checks them first.
pub fn gather_elements(x: &Tensor, axis: usize, index: &Tensor) -> Result<Tensor> {
    let shape = x.shape();
    let label = format!(
        "gather_elements {shape:?} axis {axis} index {:?}",
        index.shape()
    );
    check_gather_elements(&label, shape, axis, index)?;
    let out = Tensor::empty(x.ctx(), index.shape(), x.dtype());
    let n = out.numel();
    if n == 0 {
        return Ok(out);
    }
    let params = GatherElementsParams {
        n: n as u32,
        rank: shape.len() as u32,
        axis: axis as u32,
        axis_len: shape[axis] as u32,
        idx_shape: padded(index.shape()),
        x_strides: padded(&contiguous_strides(shape)),
    };
    x.ctx()
        .launch(&GATHER_ELEMENTS)
        .label(&label)
        .params(&params)
        .bind(&[x.buffer(), out.buffer(), index.buffer()])
        .grid(grid_1d((n as u32).div_ceil(256)))?;
    Ok(out)
}

/// The tile counts that broadcast `x` and `index` against each other off
/// `axis`, as torch.take_along_dim does: equal ranks, and off the axis each
/// pair of sizes equal or one of them 1. Returns (x's repeats, index's).
pub fn take_along_dim_repeats(
    op: &str,
    shape: &[usize],
    axis: usize,
    index_shape: &[usize],
) -> Result<(Vec<usize>, Vec<usize>)> {
    check_axis(op, shape, axis)?;
    if index_shape.len() != shape.len() {
        return Err(shape_err(
            op,
            format!(
                "index {index_shape:?} must have the rank of x {shape:?} ({})",
                shape.len()
            ),
        ));
    }
    let (mut rx, mut ri) = (vec![1; shape.len()], vec![1; shape.len()]);
    for d in (0..shape.len()).filter(|&d| d != axis) {
        match (shape[d], index_shape[d]) {
            (a, b) if a == b => {}
            (1, b) => rx[d] = b,
            (a, 1) => ri[d] = a,
            (a, b) => {
                return Err(shape_err(
                    op,
                    format!(
                        "x {shape:?} and index {index_shape:?} do not broadcast on axis {d} ({a} vs {b}; off axis {axis} sizes must match or be 1)"
                    ),
                ))
            }
        }
    }
    Ok((rx, ri))
}

/// torch.take_along_dim(x, index, axis): x and `index` (u32, x's rank)
/// broadcast against each other off `axis` (tiled, then `gather_elements`);
/// the output has the broadcast shape, with index's length on the axis.
pub fn take_along_dim(x: &Tensor, index: &Tensor, axis: usize) -> Result<Tensor> {
    let label = format!(
        "take_along_dim {:?} axis {axis} index {:?}",
        x.shape(),
        index.shape()
    );
    index.expect_dtype(&label, "index", DType::U32)?;
    let (rx, ri) = take_along_dim_repeats(&label, x.shape(), axis, index.shape())?;
    let tiled = |t: &Tensor, r: &[usize]| -> Result<Tensor> {
        if r.iter().all(|&k| k == 1) {
            Ok(t.clone())
        } else {
            repeat(t, r)
        }
    };
    gather_elements(&tiled(x, &rx)?, axis, &tiled(index, &ri)?)
}

/// The backward of `gather_elements`, dx of x's shape (x_shape): a
/// deterministic scatter-add of `g` (the index's shape) along `axis`
/// (kernels/gather_backward.wgsl).
pub fn gather_elements_backward(
    g: &Tensor,
    x_shape: &[usize],
    axis: usize,
    index: &Tensor,
) -> Result<Tensor> {
    let label = format!(
        "gather_elements backward x {x_shape:?} axis {axis} index {:?} g {:?}",
        index.shape(),
        g.shape()
    );
    check_gather_elements(&label, x_shape, axis, index)?;
    g.expect_dtype(&label, "gradient", DType::F32)?;
    if g.shape() != index.shape() {
        return Err(shape_err(
            &label,
            format!(
                "the gradient {:?} must have the index's shape {:?}",
                g.shape(),
                index.shape()
            ),
        ));
    }
    let dx = Tensor::empty(g.ctx(), x_shape, DType::F32);
    let n = dx.numel();
    if n == 0 {
        return Ok(dx);
    }
    if index.numel() == 0 {
        dx.zero_();
        return Ok(dx);
    }
    let params = ScatterElementsParams {
        n: n as u32,
        rank: x_shape.len() as u32,
        axis: axis as u32,
        pad: 0,
        x_shape: padded(x_shape),
        idx_shape: padded(index.shape()),
        idx_strides: padded(&contiguous_strides(index.shape())),
    };
    g.ctx()
        .launch(&SCATTER_ADD_ELEMENTS)
        .label(&label)
        .params(&params)
        .bind(&[g.buffer(), index.buffer(), dx.buffer()])
        .grid(grid_1d((n as u32).div_ceil(64)))?;
    Ok(dx)
}

/// `gather` with host indices of shape `indices_shape`, each checked against
/// the size of `axis` before anything is launched.
pub fn gather_host(
    x: &Tensor,
    axis: usize,
    indices: &[u32],
    indices_shape: &[usize],
) -> Result<Tensor> {
    let label = format!(
        "gather {:?} axis {axis} indices {indices_shape:?}",
        x.shape()
    );
    check_axis(&label, x.shape(), axis)?;
    check_indices(&label, x.shape(), axis, indices)?;
    let idx = Tensor::from_u32(x.ctx(), indices, indices_shape)?;
    gather(x, axis, &idx)
}

/// The error for the first index that is not below the size of `axis`.
pub fn check_indices(op: &str, shape: &[usize], axis: usize, indices: &[u32]) -> Result<()> {
    if let Some((i, &v)) = indices
        .iter()
        .enumerate()
        .find(|(_, &v)| v as usize >= shape[axis])
    {
        return Err(shape_err(
            op,
            format!(
                "index {v} (at position {i} of the indices) is out of range for axis {axis} of size {} in x {shape:?}",
                shape[axis]
            ),
        ));
    }
    Ok(())
}

/// torch.index_select: `indices` must be 1-D.
pub fn index_select(x: &Tensor, axis: usize, indices: &Tensor) -> Result<Tensor> {
    if indices.rank() != 1 {
        return Err(shape_err(
            format!("index_select {:?} axis {axis}", x.shape()),
            format!("indices {:?} must be 1-D", indices.shape()),
        ));
    }
    gather(x, axis, indices)
}

/// Rows of a `[V, D]` table for indices of any shape: `indices.shape ++ [D]`.
pub fn embedding(table: &Tensor, indices: &Tensor) -> Result<Tensor> {
    if table.rank() != 2 {
        return Err(shape_err(
            format!(
                "embedding table {:?} indices {:?}",
                table.shape(),
                indices.shape()
            ),
            format!("table {:?} must be [V, D]", table.shape()),
        ));
    }
    gather(table, 0, indices)
}

/// Reads the index tensor back and checks it (the CLI's inputs come from the
/// host, so their errors can be reported rather than clamped).
pub fn checked_host_indices(op: &str, x: &Tensor, axis: usize, indices: &Tensor) -> Result<()> {
    check_axis(op, x.shape(), axis)?;
    indices.expect_dtype(op, "indices", DType::U32)?;
    check_indices(op, x.shape(), axis, &indices.to_vec_u32()?)
}

/// torch.gather's shape checks, then the index values read back and each
/// checked against the size of `axis` (for indices from the host).
pub fn checked_elements_index(shape: &[usize], axis: usize, index: &Tensor) -> Result<()> {
    let op = format!(
        "gather_elements x {shape:?} axis {axis} index {:?}",
        index.shape()
    );
    check_gather_elements(&op, shape, axis, index)?;
    check_indices(&op, shape, axis, &index.to_vec_u32()?)
}

/// take_along_dim's shape checks, then the index values read back and each
/// checked against the size of `axis` (for indices from the host).
pub fn checked_take_along_dim_index(shape: &[usize], axis: usize, index: &Tensor) -> Result<()> {
    let op = format!(
        "take_along_dim x {shape:?} axis {axis} index {:?}",
        index.shape()
    );
    index.expect_dtype(&op, "index", DType::U32)?;
    take_along_dim_repeats(&op, shape, axis, index.shape())?;
    check_indices(&op, shape, axis, &index.to_vec_u32()?)
}

/// Tensors `x0`, `x1`, ... of a `kernel run`, in order.
fn numbered_inputs(inp: &crate::ops::registry::Inputs) -> Result<Vec<&Tensor>> {
    let mut xs = Vec::new();
    while let Some(t) = inp.opt(&format!("x{}", xs.len())) {
        xs.push(t);
    }
    if xs.is_empty() {
        inp.get("concat", "x0")?;
    }
    Ok(xs)
}

/// (axis, start, end, step) of a `kernel run` slice of a tensor of `shape`
/// (attrs axis, start, end, step with PyTorch's meaning).
pub fn slice_attrs(
    shape: &[usize],
    attrs: &crate::ops::registry::Attrs,
) -> Result<(usize, usize, usize, usize)> {
    let axis = attrs.axis_or("slice", "axis", 0, shape)?;
    let end = match attrs.get("end") {
        Some(_) => Some(attrs.i64_or("end", 0)?),
        None => None,
    };
    let (start, end, step) = python_slice_bounds(
        &format!("slice x {shape:?} axis {axis}"),
        shape[axis],
        attrs.i64_or("start", 0)?,
        end,
        attrs.i64_or("step", 1)?,
    )?;
    Ok((axis, start, end, step))
}

fn required_list(op: &str, attrs: &crate::ops::registry::Attrs, k: &str) -> Result<Vec<usize>> {
    attrs
        .usize_list(k)?
        .ok_or_else(|| shape_err(op, format!("attribute {k} is required (e.g. {k}=0,2,1)")))
}

/// `latentact kernel run gather` (registered in the op table, src/op_table.rs).
pub const GATHER_OP: KernelOp = KernelOp {
    name: "gather",
    about: "y = take(x, indices, axis) (index_select for 1-D indices); inputs x, indices (u32); attr axis=0 (negative counts from the end)",
    run: |inp, attrs| {
        let (x, idx) = (inp.get("gather", "x")?, inp.get("gather", "indices")?);
        let axis = attrs.axis_or("gather", "axis", 0, x.shape())?;
        checked_host_indices("gather", x, axis, idx)?;
        Ok(vec![("y".into(), gather(x, axis, idx)?)])
    },
};

/// `latentact kernel run gather_elements` (registered in the op table, src/op_table.rs).
pub const GATHER_ELEMENTS_OP: KernelOp = KernelOp {
    name: "gather_elements",
    about: "y = torch.gather(x, axis, index) (torch.take_along_dim when index matches x off the axis): y[c] = x[c with c[axis] = index[c]], shaped like index; inputs x, index (u32, x's rank, no longer than x off the axis); attr axis=0 (negative counts from the end)",
    run: |inp, attrs| {
        let (x, idx) = (inp.get("gather_elements", "x")?, inp.get("gather_elements", "index")?);
        let axis = attrs.axis_or("gather_elements", "axis", 0, x.shape())?;
        checked_elements_index(x.shape(), axis, idx)?;
        Ok(vec![("y".into(), gather_elements(x, axis, idx)?)])
    },
};

/// `latentact kernel run take_along_dim` (registered in the op table, src/op_table.rs).
pub const TAKE_ALONG_DIM_OP: KernelOp = KernelOp {
    name: "take_along_dim",
    about: "y = torch.take_along_dim(x, index, axis): torch.gather with x and index broadcast against each other off the axis; inputs x, index (u32, x's rank; off the axis sizes equal or 1); attr axis=0 (negative counts from the end)",
    run: |inp, attrs| {
        let (x, idx) = (inp.get("take_along_dim", "x")?, inp.get("take_along_dim", "index")?);
        let axis = attrs.axis_or("take_along_dim", "axis", 0, x.shape())?;
        checked_take_along_dim_index(x.shape(), axis, idx)?;
        Ok(vec![("y".into(), take_along_dim(x, idx, axis)?)])
    },
};

/// `latentact kernel run embedding` (registered in the op table, src/op_table.rs).
pub const EMBEDDING_OP: KernelOp = KernelOp {
    name: "embedding",
    about: "y = table[indices] (rows of a [V, D] table); inputs table, indices (u32, any shape)",
    run: |inp, _| {
        let (t, idx) = (
            inp.get("embedding", "table")?,
            inp.get("embedding", "indices")?,
        );
        if t.rank() == 2 {
            checked_host_indices("embedding", t, 0, idx)?;
        }
        Ok(vec![("y".into(), embedding(t, idx)?)])
    },
};

/// `latentact kernel run concat` (registered in the op table, src/op_table.rs).
pub const CONCAT_OP: KernelOp = KernelOp {
    name: "concat",
    about: "y = cat([x0, x1, ...], axis); inputs x0, x1, ...; attr axis=0 (negative counts from the end)",
    run: |inp, attrs| {
        let xs = numbered_inputs(inp)?;
        let rank_of = xs.first().map(|x| x.shape().to_vec()).unwrap_or_default();
        let axis = attrs.axis_or("concat", "axis", 0, &rank_of)?;
        Ok(vec![("y".into(), concat(&xs, axis)?)])
    },
};

/// `latentact kernel run slice` (registered in the op table, src/op_table.rs).
pub const SLICE_OP: KernelOp = KernelOp {
    name: "slice",
    about: "y = x[.., start:end:step, ..] along axis (PyTorch slicing: negative start/end count from the end, bounds clamp to the axis); inputs x; attrs axis=0 (negative counts from the end), start=0, end (the axis size), step=1 (positive)",
    run: |inp, attrs| {
        let x = inp.get("slice", "x")?;
        let (axis, start, end, step) = slice_attrs(x.shape(), attrs)?;
        Ok(vec![("y".into(), slice_step(x, axis, start, end, step)?)])
    },
};

/// `latentact kernel run permute` (registered in the op table, src/op_table.rs).
pub const PERMUTE_OP: KernelOp = KernelOp {
    name: "permute",
    about: "y = x.permute(perm); inputs x; attr perm=0,2,1 (negative axes count from the end)",
    run: |inp, attrs| {
        let x = inp.get("permute", "x")?;
        let perm = attrs
            .axis_list("permute", "perm", x.shape())?
            .ok_or_else(|| shape_err("permute", "attribute perm is required (e.g. perm=0,2,1)"))?;
        Ok(vec![("y".into(), permute(x, &perm)?)])
    },
};

/// `latentact kernel run transpose` (registered in the op table, src/op_table.rs).
pub const TRANSPOSE_OP: KernelOp = KernelOp {
    name: "transpose",
    about:
        "y = x.transpose(dim0, dim1); inputs x; attrs dim0=0, dim1=1 (negative count from the end)",
    run: |inp, attrs| {
        let x = inp.get("transpose", "x")?;
        let d0 = attrs.axis_or("transpose", "dim0", 0, x.shape())?;
        let d1 = attrs.axis_or("transpose", "dim1", 1, x.shape())?;
        Ok(vec![("y".into(), transpose(x, d0, d1)?)])
    },
};

/// `latentact kernel run repeat` (registered in the op table, src/op_table.rs).
pub const REPEAT_OP: KernelOp = KernelOp {
    name: "repeat",
    about: "y = x.repeat(repeats) (tile counts per axis); inputs x; attr repeats=2,1,3",
    run: |inp, attrs| {
        let reps = required_list("repeat", attrs, "repeats")?;
        Ok(vec![("y".into(), repeat(inp.get("repeat", "x")?, &reps)?)])
    },
};

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(
    ctx: &std::sync::Arc<crate::runtime::Context>,
) -> Result<Vec<crate::ops::BenchCase>> {
    use crate::ops::BenchCase;
    let mut cases = Vec::new();
    // [T, B, D] <-> [B, T, D] around attention: rows stay contiguous (vec4 path).
    let a = Tensor::full(ctx, 1.0, &[32, 30, 512]);
    cases.push(BenchCase {
        name: "shape/permute".into(),
        shape: vec![32, 30, 512],
        flops: None,
        // Read and write every element once.
        bytes: Some(8.0 * (32 * 30 * 512) as f64),
        run: Box::new(move || permute(&a, &[1, 0, 2]).map(|_| ())),
    });
    // A transpose of the last two axes: every read is strided (scalar path).
    let b = Tensor::full(ctx, 1.0, &[32, 512, 30]);
    cases.push(BenchCase {
        name: "shape/permute".into(),
        shape: vec![32, 512, 30],
        flops: None,
        bytes: Some(8.0 * (32 * 512 * 30) as f64),
        run: Box::new(move || permute(&b, &[0, 2, 1]).map(|_| ())),
    });
    // Attention's head split at the small preset: [B, T, H, 32] -> [B, H, T, 32],
    // 4 axes after merging, rows of 8 vectors.
    let h = Tensor::full(ctx, 1.0, &[32, 30, 4, 32]);
    cases.push(BenchCase {
        name: "shape/permute".into(),
        shape: vec![32, 30, 4, 32],
        flops: None,
        bytes: Some(8.0 * (32 * 30 * 4 * 32) as f64),
        run: Box::new(move || permute(&h, &[0, 2, 1, 3]).map(|_| ())),
    });
    // Feature concat of the decoder memory: [B*T, 128 | 768 | 512 | 32].
    let parts: Vec<Tensor> = [128, 768, 512, 32]
        .iter()
        .map(|&d| Tensor::full(ctx, 1.0, &[960, d]))
        .collect();
    cases.push(BenchCase {
        name: "shape/concat".into(),
        shape: vec![960, 1440],
        flops: None,
        bytes: Some(8.0 * (960 * 1440) as f64),
        run: Box::new(move || {
            let refs: Vec<&Tensor> = parts.iter().collect();
            concat(&refs, 1).map(|_| ())
        }),
    });
    // Codebook lookup: 960 codes out of a [512, 512] table.
    let table = Tensor::full(ctx, 1.0, &[512, 512]);
    let idx: Vec<u32> = (0..960u32).map(|i| (i * 37) % 512).collect();
    let idx = Tensor::from_u32(ctx, &idx, &[960])?;
    cases.push(BenchCase {
        name: "shape/gather".into(),
        shape: vec![960, 512],
        flops: None,
        // Read the 960 picked rows and the ids, write the output.
        bytes: Some((8 * 960 * 512 + 4 * 960) as f64),
        run: Box::new(move || embedding(&table, &idx).map(|_| ())),
    });
    // torch.gather of one code's score per row ([960, 512] logits, index
    // [960, 1]) and its scatter-add backward, as a cross-entropy pick would.
    let logits = Tensor::full(ctx, 1.0, &[960, 512]);
    let pick: Vec<u32> = (0..960u32).map(|i| (i * 37) % 512).collect();
    let pick = Tensor::from_u32(ctx, &pick, &[960, 1])?;
    let g = Tensor::full(ctx, 1.0, &[960, 1]);
    let (l2, p2) = (logits.clone(), pick.clone());
    cases.push(BenchCase {
        name: "shape/gather_elements".into(),
        shape: vec![960, 512],
        flops: None,
        bytes: Some((8 * 960) as f64 + 4.0 * 960.0),
        run: Box::new(move || gather_elements(&logits, 1, &pick).map(|_| ())),
    });
    cases.push(BenchCase {
        name: "shape/gather_elements_backward".into(),
        shape: vec![960, 512],
        flops: None,
        // Write dx, read the index and the gradient once per dx row.
        bytes: Some((4 * 960 * 512 + 8 * 960) as f64),
        run: Box::new(move || gather_elements_backward(&g, l2.shape(), 1, &p2).map(|_| ())),
    });
    // Every other frame of a [32, 30, 512] sequence: slice with step 2.
    let seq = Tensor::full(ctx, 1.0, &[32, 30, 512]);
    cases.push(BenchCase {
        name: "shape/slice_step".into(),
        shape: vec![32, 30, 512],
        flops: None,
        bytes: Some(8.0 * (32 * 15 * 512) as f64),
        run: Box::new(move || slice_step(&seq, 1, 0, 30, 2).map(|_| ())),
    });
    Ok(cases)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_merge_contiguous_axes() {
        // permute [32,30,512] -> [30,32,512]: the 512-long rows stay whole.
        let plan = CopyPlan::into_contiguous(vec![30, 32, 512], vec![512, 30 * 512, 1], 0);
        let s = plan.simplified();
        assert_eq!(s.dims, vec![30, 32, 512]);
        assert!(s.vectorised().is_some());
        // identity permute of [2,1,3,4] collapses to one run.
        let plan = CopyPlan::into_contiguous(vec![2, 1, 3, 4], vec![12, 12, 4, 1], 0);
        assert_eq!(plan.simplified().dims, vec![24]);
        // a wrapped (repeated) axis is never merged.
        let mut plan = CopyPlan::into_contiguous(vec![4, 3], vec![3, 1], 0);
        plan.in_mod = vec![2, 3];
        assert_eq!(plan.simplified().dims, vec![4, 3]);
    }

    #[test]
    fn the_grid_kernels_take_long_rows_of_up_to_4_axes() {
        // permute [32,30,512] -> [30,32,512]: padded to 3 axes as it is.
        let plan = CopyPlan::into_contiguous(vec![30, 32, 512], vec![512, 30 * 512, 1], 0);
        let (g, grid, four) = plan.grid(65535).unwrap();
        assert_eq!(
            (g.dims, grid, four),
            (vec![30, 32, 512], [8, 32, 30], false)
        );
        // [5, 40] gains a unit axis in front, with stride 0 on both sides.
        let plan = CopyPlan::into_contiguous(vec![5, 40], vec![41, 1], 3);
        let (g, grid, _) = plan.grid(65535).unwrap();
        assert_eq!(
            (
                g.dims,
                g.in_mod,
                g.in_strides,
                g.out_strides,
                g.in_base,
                grid
            ),
            (
                vec![1, 5, 40],
                vec![1, 5, 40],
                vec![0, 41, 1],
                vec![0, 40, 1],
                3,
                [1, 5, 1]
            )
        );
        // Rows shorter than 16 keep the flat walk, and so do 5 axes.
        assert!(CopyPlan::into_contiguous(vec![5, 15], vec![15, 1], 0)
            .grid(65535)
            .is_none());
        // [B, T, H, 32] -> [B, H, T, 32], attention's head split: 4 axes.
        let four = CopyPlan::into_contiguous(vec![2, 4, 3, 32], vec![384, 32, 128, 1], 0);
        // 4 axes take strided_copy_grid4, x over the last two (3 x 32).
        let four = four.simplified();
        assert_eq!(four.dims.len(), 4);
        let (g, grid, is_four) = four.grid(65535).unwrap();
        assert_eq!(
            (g.dims, grid, is_four),
            (vec![2, 4, 3, 32], [2, 4, 2], true)
        );
        // [3, 2, 5, 4, 16] permuted by [1, 0, 3, 2, 4]: no two axes merge.
        let five = CopyPlan::into_contiguous(vec![2, 3, 4, 5, 16], vec![320, 640, 16, 64, 1], 0);
        assert_eq!(five.simplified().dims.len(), 5);
        assert!(five.simplified().grid(65535).is_none());
        // A grid past the device's limit per dimension keeps it too.
        let tall = CopyPlan::into_contiguous(vec![70_000, 16], vec![17, 1], 0);
        assert!(tall.grid(65535).is_none());
        assert!(tall.grid(70_000).is_some());
    }

    #[test]
    fn vectorising_needs_alignment() {
        let plan = CopyPlan::into_contiguous(vec![5, 6], vec![7, 1], 0);
        assert!(plan.vectorised().is_none());
        let plan = CopyPlan::into_contiguous(vec![5, 8], vec![12, 1], 4);
        let v = plan.vectorised().unwrap();
        assert_eq!(
            (v.dims, v.in_strides, v.in_base),
            (vec![5, 2], vec![3, 1], 1)
        );
    }
}
