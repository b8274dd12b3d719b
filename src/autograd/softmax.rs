//! Differentiable softmax / log-softmax over the last axis, and the launcher
//! of their backward kernel (kernels/softmax_backward.wgsl).

use crate::autograd::Var;
use crate::ops::softmax as fwd;
use crate::runtime::{grid_1d, shape_err, DType, KernelSpec, Result, Tensor};

const SOURCE: &str = include_str!("../../kernels/softmax_backward.wgsl");

/// dx from the saved output `y` (softmax probabilities, or log-probabilities when `log`).
pub fn softmax_backward(y: &Tensor, dy: &Tensor, log: bool) -> Result<Tensor> {
    let name = format!(
        "{} backward {:?}",
        if log { "log_softmax" } else { "softmax" },
        y.shape()
    );
    if dy.shape() != y.shape() || y.rank() == 0 {
        return Err(shape_err(
            &name,
            format!("dy {:?} must match y {:?}", dy.shape(), y.shape()),
        ));
    }
    let n = y.dim(-1);
    let rows = y.numel() / n.max(1);
    let dx = Tensor::empty(y.ctx(), y.shape(), DType::F32);
    let spec = KernelSpec {
        key: "softmax_backward",
        source: SOURCE,
        entry: "softmax_backward",
        constants: &[],
    };
    y.ctx().dispatch(
        &name,
        &spec,
        &[rows as u32, n as u32, log as u32, 0],
        &[y.buffer(), dy.buffer(), dx.buffer()],
        grid_1d((rows as u32).div_ceil(64)),
    )?;
    Ok(dx)
}

fn record(x: &Var, log: bool) -> Result<Var> {
    let y = if log {
        fwd::log_softmax(&x.value)?
    } else {
        fwd::softmax(&x.value)?
    };
    let saved = y.clone();
    Ok(x.tape().record(
        if log { "log_softmax" } else { "softmax" },
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(softmax_backward(&saved, g, log)?)])),
    ))
}

/// Softmax over the last axis.
pub fn softmax(x: &Var) -> Result<Var> {
    record(x, false)
}

/// Log-softmax over the last axis.
pub fn log_softmax(x: &Var) -> Result<Var> {
    record(x, true)
}
