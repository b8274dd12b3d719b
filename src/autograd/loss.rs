//! Differentiable losses (SPEC §4), mean-reduced to a `[1]` tensor. Targets,
//! labels and masks are constants.

use crate::autograd::Var;
use crate::ops::loss::{self as kernels, Pointwise};
use crate::ops::{elementwise as ew, reduce};
use crate::runtime::{Result, Tensor};

/// Mean of a pointwise loss over all elements.
pub fn pointwise(x: &Var, target: &Tensor, kind: Pointwise) -> Result<Var> {
    let n = x.value.numel();
    let terms = kernels::pointwise_terms(&x.value, target, kind)?;
    let total = reduce::sum(&terms.reshape(&[n])?, 0, true)?;
    let loss = ew::unary(&total, ew::Unary::MulScalar(1.0 / n as f32))?;
    let (xv, tv) = (x.value.clone(), target.clone());
    Ok(x.tape().record(
        "pointwise_loss",
        &[x],
        loss,
        Box::new(move |g| {
            Ok(vec![Some(kernels::pointwise_grad(
                &xv,
                &tv,
                kind,
                g,
                1.0 / n as f32,
            )?)])
        }),
    ))
}

/// Mean |x − target| over all elements, a `[1]` variable.
pub fn l1(x: &Var, target: &Tensor) -> Result<Var> {
    pointwise(x, target, Pointwise::L1)
}
/// Mean SmoothL1 (PyTorch's, with `beta`) over all elements.
pub fn smooth_l1(x: &Var, target: &Tensor, beta: f32) -> Result<Var> {
    pointwise(x, target, Pointwise::SmoothL1 { beta })
}
/// Mean (x − target)² over all elements.
pub fn mse(x: &Var, target: &Tensor) -> Result<Var> {
    pointwise(x, target, Pointwise::Mse)
}
/// Mean binary cross-entropy of logits x against targets in [0, 1], positives weighted by `pos_weight`.
pub fn bce_with_logits(x: &Var, target: &Tensor, pos_weight: f32) -> Result<Var> {
    pointwise(x, target, Pointwise::BceWithLogits { pos_weight })
}

/// Cross-entropy of logits `[N, K]` against u32 labels `[N]`, averaged over the
/// rows where `mask` is 1 (all rows without a mask). A mask of all zeros gives
/// a loss of 0 rather than NaN.
pub fn cross_entropy(logits: &Var, labels: &Tensor, mask: Option<&Tensor>) -> Result<Var> {
    let ctx = logits.value.ctx();
    let n = logits.value.dim(0);
    let mask = match mask {
        Some(m) => m.clone(),
        None => Tensor::full(ctx, 1.0, &[n]),
    };
    let terms = kernels::cross_entropy_terms(&logits.value, labels, &mask)?;
    let count = ew::unary(&reduce::sum(&mask, 0, true)?, ew::Unary::ClampMin(1.0))?;
    let loss = ew::div(&reduce::sum(&terms, 0, true)?, &count)?;
    let (lv, lab) = (logits.value.clone(), labels.clone());
    Ok(logits.tape().record(
        "cross_entropy",
        &[logits],
        loss,
        Box::new(move |g| {
            let scaled = ew::div(g, &count)?;
            Ok(vec![Some(kernels::cross_entropy_grad(
                &lv, &lab, &mask, &scaled, 1.0,
            )?)])
        }),
    ))
}
