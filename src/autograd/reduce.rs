//! Differentiable reductions. The backward of a sum spreads the gradient
//! back over the reduced axis (a repeat of the keepdim-shaped gradient).

use crate::autograd::Var;
use crate::ops::{elementwise as ew, reduce, shape};
use crate::runtime::{shape_err, Result, Tensor};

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

/// Sum of every element, as a [1] tensor.
pub fn sum_all(x: &Var) -> Result<Var> {
    let flat = reshape(x, &[x.value.numel()])?;
    sum(&flat, 0, true)
}

/// Mean of every element, as a [1] tensor.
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
