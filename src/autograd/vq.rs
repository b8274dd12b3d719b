//! Differentiable pieces of the vector quantiser: the straight-through
//! estimator `x + (x_q - x).detach()` and Gumbel-softmax sampling (soft, or
//! hard with the straight-through gradient of the soft sample).

use crate::autograd::softmax::softmax_backward;
use crate::autograd::Var;
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::gumbel;
use crate::runtime::{shape_err, DType, Result, Tensor};

/// The value x_q with the gradient of x: `x + (x_q - x).detach()` in one
/// node. The gradient reaches x unchanged and nothing reaches x_q (it is a
/// tensor, not a variable: in the EMA codebook it carries no gradient).
pub fn straight_through(x: &Var, x_q: &Tensor) -> Result<Var> {
    if x_q.shape() != x.shape() {
        return Err(shape_err(
            "straight_through",
            format!(
                "x_q {:?} must have the shape of x {:?}",
                x_q.shape(),
                x.shape()
            ),
        ));
    }
    x_q.expect_dtype("straight_through", "x_q", DType::F32)?;
    Ok(x.tape().record(
        "straight_through",
        &[x],
        x_q.clone(),
        Box::new(|g| Ok(vec![Some(g.clone())])),
    ))
}

/// PyTorch's `gumbel_softmax(logits, tau, hard)` per row of logits [N, K],
/// with the device RNG's (seed, offset) (see `ops::gumbel`). The soft sample
/// is y = softmax((logits + g) / tau); with `hard` the value is its one-hot
/// argmax and the gradient is the soft sample's (y_hard - y_soft.detach() +
/// y_soft): d logits = softmax_backward(y_soft, dy) / tau.
pub fn gumbel_softmax(logits: &Var, tau: f32, seed: u32, offset: u32, hard: bool) -> Result<Var> {
    let soft = gumbel::gumbel_softmax(&logits.value, tau, seed, offset, false)?;
    let value = if hard {
        gumbel::gumbel_softmax(&logits.value, tau, seed, offset, true)?
    } else {
        soft.clone()
    };
    Ok(logits.tape().record(
        "gumbel_softmax",
        &[logits],
        value,
        Box::new(move |g| {
            let dz = softmax_backward(&soft, g, false)?;
            Ok(vec![Some(ew::unary(&dz, Unary::MulScalar(1.0 / tau))?)])
        }),
    ))
}
