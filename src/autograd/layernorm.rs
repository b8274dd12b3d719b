//! Differentiable layer norm, and the launcher of its backward kernels
//! (kernels/layernorm_backward.wgsl).

use crate::autograd::Var;
use crate::ops::layernorm::layer_norm;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("layernorm_backward.wgsl");

crate::params! {
    /// Parameters of `kernels/layernorm_backward.wgsl`.
    pub(crate) struct LayerNormBackwardParams = Params {
        rows: u32,
        n: u32,
        has_weight: u32,
        pad: u32,
    }
}

const LAYERNORM_DX: Kernel<LayerNormBackwardParams> = Kernel::new(SOURCE, "layernorm_dx");
const LAYERNORM_DPARAMS: Kernel<LayerNormBackwardParams> = Kernel::new(SOURCE, "layernorm_dparams");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[LAYERNORM_DX.info(), LAYERNORM_DPARAMS.info()];

/// Gradients of a layer norm's input and affine parameters.
pub struct LayerNormGrads {
    /// Gradient of the input, its shape.
    pub dx: Tensor,
    /// Gradient of the scale, `[C]`.
    pub dweight: Tensor,
    /// Gradient of the shift, `[C]`.
    pub dbias: Tensor,
}

/// Gradients of layer norm over the last axis from the saved mean and rstd.
pub fn layer_norm_backward(
    x: &Tensor,
    dy: &Tensor,
    mean: &Tensor,
    rstd: &Tensor,
    weight: Option<&Tensor>,
) -> Result<LayerNormGrads> {
    let name = format!("layer_norm backward {:?}", x.shape());
    if dy.shape() != x.shape() {
        return Err(shape_err(
            &name,
            format!("dy {:?} must match x {:?}", dy.shape(), x.shape()),
        ));
    }
    let n = x.dim(-1);
    let rows = x.numel() / n.max(1);
    if mean.numel() != rows || rstd.numel() != rows {
        return Err(shape_err(
            &name,
            format!(
                "mean {:?} / rstd {:?} must have {rows} rows",
                mean.shape(),
                rstd.shape()
            ),
        ));
    }
    let ctx = x.ctx();
    let dummy;
    let w = match weight {
        Some(w) => w,
        None => {
            dummy = Tensor::zeros(ctx, &[1]);
            &dummy
        }
    };
    let params = LayerNormBackwardParams {
        rows: rows as u32,
        n: n as u32,
        has_weight: weight.is_some() as u32,
        pad: 0,
    };
    let dx = Tensor::empty(ctx, x.shape(), DType::F32);
    ctx.launch(&LAYERNORM_DX)
        .label(&name)
        .params(&params)
        .bind(&[
            x.buffer(),
            dy.buffer(),
            mean.buffer(),
            rstd.buffer(),
            w.buffer(),
            dx.buffer(),
        ])
        .grid(grid_1d((rows as u32).div_ceil(64)))?;
    let dparams = Tensor::empty(ctx, &[2 * n], DType::F32);
    ctx.launch(&LAYERNORM_DPARAMS)
        .label(&name)
        .params(&params)
        .bind(&[
            x.buffer(),
            dy.buffer(),
            mean.buffer(),
            rstd.buffer(),
            dparams.buffer(),
        ])
        .grid(grid_1d((n as u32).div_ceil(64)))?;
    let dweight = crate::ops::shape::slice(&dparams, 0, 0, n)?;
    let dbias = crate::ops::shape::slice(&dparams, 0, n, 2 * n)?;
    Ok(LayerNormGrads { dx, dweight, dbias })
}

/// Layer norm over the last axis, PyTorch semantics.
pub fn layer_norm_var(x: &Var, weight: Option<&Var>, bias: Option<&Var>, eps: f32) -> Result<Var> {
    let out = layer_norm(
        &x.value,
        weight.map(|w| &w.value),
        bias.map(|b| &b.value),
        eps,
    )?;
    let xv = x.value.clone();
    let wv = weight.map(|w| w.value.clone());
    let (mean, rstd) = (out.mean, out.rstd);
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let mut inputs = vec![x];
    inputs.extend(weight);
    inputs.extend(bias);
    Ok(x.tape().record(
        "layer_norm",
        &inputs,
        out.y,
        Box::new(move |g| {
            let grads = layer_norm_backward(&xv, g, &mean, &rstd, wv.as_ref())?;
            let mut result = vec![Some(grads.dx)];
            if has_w {
                result.push(Some(grads.dweight));
            }
            if has_b {
                result.push(Some(grads.dbias));
            }
            Ok(result)
        }),
    ))
}
