//! Differentiable matmul with the fused bias + activation epilogue. The
//! backward needs no kernel of its own: the operand gradients are two more
//! matmuls with the transposes chosen so that no explicit transpose is made.
//!
//! With op(x) = x or xᵀ per the flags, C = op(a) · op(b) and gz the gradient
//! at the pre-activation:
//!   d op(a) = gz · op(b)ᵀ,   d op(b) = op(a)ᵀ · gz,   dbias = Σ_rows gz.

use crate::autograd::Var;
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::matmul::{matmul, Activation, MatmulOpts};
use crate::ops::reduce;
use crate::runtime::{numel, Result, Tensor};

fn mm(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool) -> Result<Tensor> {
    matmul(
        a,
        b,
        &MatmulOpts {
            trans_a,
            trans_b,
            bias: None,
            activation: Activation::None,
        },
    )
}

/// Sums a gradient computed per batch back onto an operand that had no
/// batch axes (it was shared by every batch).
fn fold_batches(g: Tensor, operand_rank: usize) -> Result<Tensor> {
    if g.rank() == operand_rank {
        return Ok(g);
    }
    let mat = &g.shape()[g.rank() - 2..];
    let batches = numel(&g.shape()[..g.rank() - 2]);
    let flat = g.reshape(&[batches, mat[0], mat[1]])?;
    reduce::sum(&flat, 0, false)
}

/// `act(op(a) @ op(b) + bias)`; any of a, b, bias may be a constant.
pub fn matmul_var(
    a: &Var,
    b: &Var,
    bias: Option<&Var>,
    trans_a: bool,
    trans_b: bool,
    activation: Activation,
) -> Result<Var> {
    // GELU's derivative needs the pre-activation: keep it unfused on the tape.
    if activation == Activation::Gelu {
        let z = matmul_var(a, b, bias, trans_a, trans_b, Activation::None)?;
        return crate::autograd::elementwise::unary(&z, Unary::Gelu);
    }
    let opts = MatmulOpts {
        trans_a,
        trans_b,
        bias: bias.map(|v| &v.value),
        activation,
    };
    let y = matmul(&a.value, &b.value, &opts)?;
    let (av, bv, yv) = (a.value.clone(), b.value.clone(), y.clone());
    let has_bias = bias.is_some();
    let mut inputs = vec![a, b];
    inputs.extend(bias);
    Ok(a.tape().record(
        "matmul",
        &inputs,
        y,
        Box::new(move |g| {
            // Gradient at the pre-activation, from the saved output (relu: y > 0
            // exactly when z > 0; sigmoid and tanh are functions of y).
            let gz = match activation {
                Activation::None => g.clone(),
                Activation::Relu => ew::unary_backward(&yv, &yv, g, Unary::Relu)?,
                Activation::Sigmoid => ew::unary_backward(&yv, &yv, g, Unary::Sigmoid)?,
                Activation::Tanh => ew::unary_backward(&yv, &yv, g, Unary::Tanh)?,
                Activation::Gelu => unreachable!("handled unfused above"),
            };
            let da = match (trans_a, trans_b) {
                (false, false) => mm(&gz, &bv, false, true)?,
                (false, true) => mm(&gz, &bv, false, false)?,
                (true, tb) => mm(&bv, &gz, tb, true)?,
            };
            let db = if !trans_b {
                // The shared-weight case (a batched, b not, a row-major) is one
                // tall product aᵀ·gz over all batch rows.
                if av.rank() > 2 && bv.rank() == 2 && !trans_a {
                    let k = av.dim(-1);
                    let rows = av.numel() / k;
                    mm(
                        &av.reshape(&[rows, k])?,
                        &gz.reshape(&[rows, gz.dim(-1)])?,
                        true,
                        false,
                    )?
                } else {
                    mm(&av, &gz, !trans_a, false)?
                }
            } else if av.rank() > 2 && bv.rank() == 2 && !trans_a {
                let k = av.dim(-1);
                let rows = av.numel() / k;
                mm(
                    &gz.reshape(&[rows, gz.dim(-1)])?,
                    &av.reshape(&[rows, k])?,
                    true,
                    false,
                )?
            } else {
                mm(&gz, &av, true, trans_a)?
            };
            let mut grads = vec![
                Some(fold_batches(da, av.rank())?),
                Some(fold_batches(db, bv.rank())?),
            ];
            if has_bias {
                let n = gz.dim(-1);
                grads.push(Some(reduce::sum(
                    &gz.reshape(&[gz.numel() / n, n])?,
                    0,
                    false,
                )?));
            }
            Ok(grads)
        }),
    ))
}

/// Plain a @ b.
pub fn mm_var(a: &Var, b: &Var) -> Result<Var> {
    matmul_var(a, b, None, false, false, Activation::None)
}
