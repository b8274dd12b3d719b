//! Differentiable reductions. The backward of a sum spreads the gradient
//! back over the reduced axis (a repeat of the keepdim-shaped gradient).

use crate::autograd::Var;
use crate::ops::{elementwise as ew, reduce, shape};
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, numel, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("reduce_backward.wgsl");

crate::params! {
    /// Parameters of `max_backward` (`kernels/reduce_backward.wgsl`).
    pub(crate) struct MaxBackwardParams = Params {
        outer: u32,
        n: u32,
        inner: u32,
        _pad: u32,
    }
}

const MAX_BACKWARD: Kernel<MaxBackwardParams> = Kernel::new(SOURCE, "max_backward");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[MAX_BACKWARD.info()];

fn axis_index(x: &Tensor, axis: isize) -> Result<usize> {
    let r = x.rank() as isize;
    let a = if axis < 0 { axis + r } else { axis };
    if a < 0 || a >= r {
        return Err(shape_err(
            "reduce",
            format!("axis {axis} out of range for {:?}", x.shape()),
        ));
    }
    Ok(a as usize)
}

/// Gradient of a keepdim-reduced tensor, repeated back over the axis.
fn spread(g: &Tensor, x_shape: &[usize], axis: usize) -> Result<Tensor> {
    let mut kept = x_shape.to_vec();
    kept[axis] = 1;
    let g = g.reshape(&kept)?;
    let mut repeats = vec![1; x_shape.len()];
    repeats[axis] = x_shape[axis];
    shape::repeat(&g, &repeats)
}

/// The sum over `axis` (negative counts from the end).
pub fn sum(x: &Var, axis: isize, keepdim: bool) -> Result<Var> {
    let a = axis_index(&x.value, axis)?;
    let y = reduce::sum(&x.value, axis, keepdim)?;
    let shape = x.shape().to_vec();
    Ok(x.tape().record(
        "sum",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(spread(g, &shape, a)?)])),
    ))
}

/// The mean over `axis` (negative counts from the end).
pub fn mean(x: &Var, axis: isize, keepdim: bool) -> Result<Var> {
    let a = axis_index(&x.value, axis)?;
    let y = reduce::mean(&x.value, axis, keepdim)?;
    let shape = x.shape().to_vec();
    let inv = 1.0 / shape[a] as f32;
    Ok(x.tape().record(
        "mean",
        &[x],
        y,
        Box::new(move |g| {
            Ok(vec![Some(ew::unary(
                &spread(g, &shape, a)?,
                ew::Unary::MulScalar(inv),
            )?)])
        }),
    ))
}

/// dx of a max over `axis` from the forward's argmax (kernels/reduce_backward.wgsl).
pub fn max_backward(g: &Tensor, argmax: &Tensor, x_shape: &[usize], axis: usize) -> Result<Tensor> {
    let name = format!("max backward {x_shape:?} axis {axis}");
    let (outer, n, inner) = (
        numel(&x_shape[..axis]),
        x_shape[axis],
        numel(&x_shape[axis + 1..]),
    );
    if g.numel() != outer * inner || argmax.numel() != outer * inner {
        return Err(shape_err(
            &name,
            format!(
                "gradient {:?} / argmax {:?} do not match",
                g.shape(),
                argmax.shape()
            ),
        ));
    }
    argmax.expect_dtype(&name, "argmax", DType::U32)?;
    let dx = Tensor::empty(g.ctx(), x_shape, DType::F32);
    let total = (outer * n * inner) as u32;
    g.ctx()
        .launch(&MAX_BACKWARD)
        .label(&name)
        .params(&MaxBackwardParams {
            outer: outer as u32,
            n: n as u32,
            inner: inner as u32,
            _pad: 0,
        })
        .bind(&[g.buffer(), argmax.buffer(), dx.buffer()])
        .grid(grid_1d(total.div_ceil(256)))?;
    Ok(dx)
}

/// Max over `axis`; the gradient goes to the (first) maximal element.
pub fn max(x: &Var, axis: isize, keepdim: bool) -> Result<Var> {
    let a = axis_index(&x.value, axis)?;
    let (y, argmax) = reduce::max_with_index(&x.value, axis, keepdim)?;
    let shape = x.shape().to_vec();
    Ok(x.tape().record(
        "max",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(max_backward(g, &argmax, &shape, a)?)])),
    ))
}

/// Sum of every element, as a `[1]` tensor.
pub fn sum_all(x: &Var) -> Result<Var> {
    let flat = reshape(x, &[x.value.numel()])?;
    sum(&flat, 0, true)
}

/// Mean of every element, as a `[1]` tensor.
pub fn mean_all(x: &Var) -> Result<Var> {
    let flat = reshape(x, &[x.value.numel()])?;
    mean(&flat, 0, true)
}

/// A view with another shape; the gradient is viewed back.
pub fn reshape(x: &Var, shape: &[usize]) -> Result<Var> {
    let y = x.value.reshape(shape)?;
    let from = x.shape().to_vec();
    Ok(x.tape().record(
        "reshape",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(g.reshape(&from)?)])),
    ))
}
