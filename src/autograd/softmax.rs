//! Differentiable softmax / log-softmax over the last axis, and the launcher
//! of their backward kernel (kernels/softmax_backward.wgsl).

use crate::autograd::Var;
use crate::ops::softmax as fwd;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("softmax_backward.wgsl");

crate::params! {
    /// Parameters of `kernels/softmax_backward.wgsl`.
    pub(crate) struct SoftmaxBackwardParams = Params {
        rows: u32,
        n: u32,
        log: u32,
        pad: u32,
    }
}

const SOFTMAX_BACKWARD: Kernel<SoftmaxBackwardParams> = Kernel::new(SOURCE, "softmax_backward");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[SOFTMAX_BACKWARD.info()];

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
    y.ctx()
        .launch(&SOFTMAX_BACKWARD)
        .label(&name)
        .params(&SoftmaxBackwardParams {
            rows: rows as u32,
            n: n as u32,
            log: log as u32,
            pad: 0,
        })
        .bind(&[y.buffer(), dy.buffer(), dx.buffer()])
        .grid(grid_1d((rows as u32).div_ceil(64)))?;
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
