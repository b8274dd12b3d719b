//! Differentiable shape ops. Most backwards are other shape ops (slices of a
//! concat, the inverse permutation, a sum over repeats); gather's is a
//! deterministic scatter-add kernel (kernels/gather_backward.wgsl).

use crate::autograd::Var;
use crate::ops::shape::GATHER_BACKWARD_SOURCE;
use crate::ops::{elementwise as ew, shape};
use crate::runtime::kernel::{Kernel, KernelInfo};
use crate::runtime::{grid_1d, numel, shape_err, DType, Result, Tensor};

crate::params! {
    /// Parameters of `scatter_add` (`kernels/gather_backward.wgsl`).
    pub(crate) struct ScatterParams = Params {
        outer: u32,
        a: u32,
        inner: u32,
        j: u32,
    }
}

const SCATTER_ADD: Kernel<ScatterParams> = Kernel::new(GATHER_BACKWARD_SOURCE, "scatter_add");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[SCATTER_ADD.info()];

/// dx of `gather(x, axis, indices)` for a gradient `g` of the gather's output.
pub fn gather_backward(
    g: &Tensor,
    x_shape: &[usize],
    axis: usize,
    indices: &Tensor,
) -> Result<Tensor> {
    let name = format!(
        "gather backward {x_shape:?} axis {axis} indices {:?}",
        indices.shape()
    );
    let outer = numel(&x_shape[..axis]);
    let inner = numel(&x_shape[axis + 1..]);
    let (a, j) = (x_shape[axis], indices.numel());
    if g.numel() != outer * j * inner {
        return Err(shape_err(
            &name,
            format!("gradient {:?} does not match the gather output", g.shape()),
        ));
    }
    let dx = Tensor::empty(g.ctx(), x_shape, DType::F32);
    let invocations = outer * a * inner.div_ceil(8);
    g.ctx()
        .launch(&SCATTER_ADD)
        .label(&name)
        .params(&ScatterParams {
            outer: outer as u32,
            a: a as u32,
            inner: inner as u32,
            j: j as u32,
        })
        .bind(&[g.buffer(), indices.buffer(), dx.buffer()])
        .grid(grid_1d((invocations as u32).div_ceil(64)))?;
    Ok(dx)
}

/// numpy.take along `axis` with constant u32 indices.
pub fn gather(x: &Var, axis: usize, indices: &Tensor) -> Result<Var> {
    let y = shape::gather(&x.value, axis, indices)?;
    let (xs, idx) = (x.shape().to_vec(), indices.clone());
    Ok(x.tape().record(
        "gather",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(gather_backward(g, &xs, axis, &idx)?)])),
    ))
}

/// torch.gather(x, axis, index) with a constant u32 index; the backward is
/// the scatter-add `shape::gather_elements_backward`.
pub fn gather_elements(x: &Var, axis: usize, index: &Tensor) -> Result<Var> {
    let y = shape::gather_elements(&x.value, axis, index)?;
    let (xs, idx) = (x.shape().to_vec(), index.clone());
    Ok(x.tape().record(
        "gather_elements",
        &[x],
        y,
        Box::new(move |g| {
            Ok(vec![Some(shape::gather_elements_backward(
                g, &xs, axis, &idx,
            )?)])
        }),
    ))
}

/// Rows of a [V, D] table.
pub fn embedding(table: &Var, indices: &Tensor) -> Result<Var> {
    if table.value.rank() != 2 {
        return Err(shape_err(
            "embedding",
            format!("table {:?} must be [V, D]", table.shape()),
        ));
    }
    gather(table, 0, indices)
}

/// Concatenation of `xs` along `axis`.
pub fn concat(xs: &[&Var], axis: usize) -> Result<Var> {
    let Some(first) = xs.first() else {
        return Err(shape_err("concat", "no inputs"));
    };
    let values: Vec<&Tensor> = xs.iter().map(|v| &v.value).collect();
    let y = shape::concat(&values, axis)?;
    let sizes: Vec<usize> = xs.iter().map(|v| v.shape()[axis]).collect();
    Ok(first.tape().record(
        "concat",
        xs,
        y,
        Box::new(move |g| {
            let mut start = 0;
            let mut grads = Vec::new();
            for &len in &sizes {
                grads.push(Some(shape::slice(g, axis, start, start + len)?));
                start += len;
            }
            Ok(grads)
        }),
    ))
}

/// x[start..end] along `axis`; the backward pads the gradient with zeros.
pub fn slice(x: &Var, axis: usize, start: usize, end: usize) -> Result<Var> {
    slice_step(x, axis, start, end, 1)
}

/// `x[start:end:step]` along `axis` (step > 0); the backward writes the
/// gradient into a zero tensor at every step-th position.
pub fn slice_step(x: &Var, axis: usize, start: usize, end: usize, step: usize) -> Result<Var> {
    let y = shape::slice_step(&x.value, axis, start, end, step)?;
    let xs = x.shape().to_vec();
    Ok(x.tape().record(
        "slice",
        &[x],
        y,
        Box::new(move |g| {
            Ok(vec![Some(shape::slice_step_backward(
                g, &xs, axis, start, end, step,
            )?)])
        }),
    ))
}

/// The axes of x reordered: output axis i is input axis `perm[i]`.
pub fn permute(x: &Var, perm: &[usize]) -> Result<Var> {
    let y = shape::permute(&x.value, perm)?;
    let mut inverse = vec![0; perm.len()];
    for (i, &p) in perm.iter().enumerate() {
        inverse[p] = i;
    }
    Ok(x.tape().record(
        "permute",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(shape::permute(g, &inverse)?)])),
    ))
}

/// x with axes `dim0` and `dim1` swapped.
pub fn transpose(x: &Var, dim0: usize, dim1: usize) -> Result<Var> {
    let rank = x.value.rank();
    if dim0 >= rank || dim1 >= rank {
        return Err(shape_err(
            "transpose",
            format!("dims {dim0}, {dim1} out of range for {:?}", x.shape()),
        ));
    }
    let mut perm: Vec<usize> = (0..rank).collect();
    perm.swap(dim0, dim1);
    permute(x, &perm)
}

/// torch.take_along_dim on the tape: x is tiled to the broadcast shape
/// (its gradient sums the tiles back), then gathered.
pub fn take_along_dim(x: &Var, index: &Tensor, axis: usize) -> Result<Var> {
    let label = format!("take_along_dim {:?} axis {axis}", x.shape());
    let (rx, ri) = shape::take_along_dim_repeats(&label, x.shape(), axis, index.shape())?;
    let x = if rx.iter().all(|&k| k == 1) {
        x.clone()
    } else {
        repeat(x, &rx)?
    };
    let index = if ri.iter().all(|&k| k == 1) {
        index.clone()
    } else {
        shape::repeat(index, &ri)?
    };
    gather_elements(&x, axis, &index)
}

/// torch.Tensor.repeat; the backward sums the gradient over the tiles.
pub fn repeat(x: &Var, repeats: &[usize]) -> Result<Var> {
    let y = shape::repeat(&x.value, repeats)?;
    let xs = x.shape().to_vec();
    let reps = repeats.to_vec();
    Ok(x.tape().record(
        "repeat",
        &[x],
        y,
        Box::new(move |g| {
            // View g as [r0, d0, r1, d1, ...] and sum over the r axes.
            let mut padded = vec![1; reps.len() - xs.len()];
            padded.extend_from_slice(&xs);
            let tiled: Vec<usize> = reps
                .iter()
                .zip(&padded)
                .flat_map(|(&r, &d)| [r, d])
                .collect();
            let kept: Vec<usize> = padded.iter().flat_map(|&d| [1, d]).collect();
            let summed = ew::sum_to_shape(&g.reshape(&tiled)?, &kept)?;
            Ok(vec![Some(summed.reshape(&xs)?)])
        }),
    ))
}
