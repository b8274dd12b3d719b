//! Differentiable elementwise ops. Broadcasting in the forward becomes a sum
//! over the broadcast axes in the backward (`sum_to_shape`).

use crate::autograd::Var;
use crate::ops::elementwise::{self as ew, Binary, Unary};
use crate::runtime::{shape_err, Result};

/// A unary elementwise op on the tape.
pub fn unary(x: &Var, op: Unary) -> Result<Var> {
    if matches!(op, Unary::GreaterThan(_)) {
        return Err(shape_err(
            "unary",
            "GreaterThan is a mask: it has no gradient; compute it on constants",
        ));
    }
    let y = ew::unary(&x.value, op)?;
    let (xs, ys) = (x.value.clone(), y.clone());
    Ok(x.tape().record(
        "unary",
        &[x],
        y,
        Box::new(move |g| Ok(vec![Some(ew::unary_backward(&xs, &ys, g, op)?)])),
    ))
}

/// max(x, 0).
pub fn relu(x: &Var) -> Result<Var> {
    unary(x, Unary::Relu)
}
/// 1 / (1 + e^−x).
pub fn sigmoid(x: &Var) -> Result<Var> {
    unary(x, Unary::Sigmoid)
}
/// tanh(x).
pub fn tanh(x: &Var) -> Result<Var> {
    unary(x, Unary::Tanh)
}
/// x · s for a constant s.
pub fn scale(x: &Var, s: f32) -> Result<Var> {
    unary(x, Unary::MulScalar(s))
}

/// A binary elementwise op with broadcasting; each operand's gradient is summed back to its own shape.
pub fn binary(a: &Var, b: &Var, op: Binary) -> Result<Var> {
    let out = ew::binary(&a.value, &b.value, op)?;
    let (av, bv, ov) = (a.value.clone(), b.value.clone(), out.clone());
    let backward = move |g: &crate::Tensor| -> Result<Vec<Option<crate::Tensor>>> {
        // Gradients at the broadcast (output) shape, then summed back.
        let (ga, gb) = match op {
            Binary::Add => (g.clone(), g.clone()),
            Binary::Sub => (g.clone(), ew::unary(g, Unary::Neg)?),
            Binary::Mul => (ew::mul(g, &bv)?, ew::mul(g, &av)?),
            Binary::Div => {
                // d/da = 1/b; d/db = -a/b^2 = -(1/b) * out.
                let ga = ew::div(g, &bv)?;
                let gb = ew::unary(&ew::mul(&ga, &ov)?, Unary::Neg)?;
                (ga, gb)
            }
            // The gradient goes to the operand that was picked; on ties (measure
            // zero) it goes to b for max and to a for min.
            Binary::Max => {
                let ga = ew::mul(g, &ew::binary(&av, &bv, Binary::Greater)?)?;
                let gb = ew::sub(g, &ga)?;
                (ga, gb)
            }
            Binary::Min => {
                let gb = ew::mul(g, &ew::binary(&av, &bv, Binary::Greater)?)?;
                let ga = ew::sub(g, &gb)?;
                (ga, gb)
            }
            Binary::Pow => {
                // d/da a^b = b a^(b-1) = b out / a;  d/db a^b = out ln a.
                let ga = ew::mul(g, &ew::div(&ew::mul(&bv, &ov)?, &av)?)?;
                let gb = ew::mul(g, &ew::mul(&ov, &ew::unary(&av, Unary::Log)?)?)?;
                (ga, gb)
            }
            Binary::Greater => {
                return Err(shape_err("binary", "Greater is a mask: it has no gradient"))
            }
        };
        Ok(vec![
            Some(ew::sum_to_shape(&ga, av.shape())?),
            Some(ew::sum_to_shape(&gb, bv.shape())?),
        ])
    };
    Ok(a.tape().record("binary", &[a, b], out, Box::new(backward)))
}

/// a + b, broadcast.
pub fn add(a: &Var, b: &Var) -> Result<Var> {
    binary(a, b, Binary::Add)
}
/// a − b, broadcast.
pub fn sub(a: &Var, b: &Var) -> Result<Var> {
    binary(a, b, Binary::Sub)
}
/// a · b, broadcast.
pub fn mul(a: &Var, b: &Var) -> Result<Var> {
    binary(a, b, Binary::Mul)
}
/// a / b, broadcast.
pub fn div(a: &Var, b: &Var) -> Result<Var> {
    binary(a, b, Binary::Div)
}
