//! AdamW (PyTorch semantics: decoupled weight decay, bias-corrected moments)
//! as one fused kernel per parameter tensor, with optional global-norm
//! clipping computed on the device. Launchers for kernels/adamw.wgsl and
//! kernels/grad_clip.wgsl.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::runtime::kernel::{vec4_or, Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, Context, DType, Result, Tensor};

const ADAMW: Source = crate::kernel_source!("adamw.wgsl");
const CLIP: Source = crate::kernel_source!("grad_clip.wgsl");

crate::params! {
    /// Parameters of `adamw_step` (`kernels/adamw.wgsl`).
    pub(crate) struct AdamParams = AdamParams {
        n: u32,
        lr: f32,
        beta1: f32,
        beta2: f32,
        eps: f32,
        weight_decay: f32,
        // 1 - beta^t, computed on the host in f64.
        bias_c1: f32,
        bias_c2: f32,
    }
}

crate::params! {
    /// Parameters of `sumsq_partial` (`kernels/grad_clip.wgsl`).
    pub(crate) struct PartialParams = PartialParams {
        n: u32,
        slot0: u32,
    }
}

crate::params! {
    /// Parameters of `clip_scale` (`kernels/grad_clip.wgsl`).
    pub(crate) struct ScaleParams = ScaleParams {
        slots: u32,
        max_norm: f32,
    }
}

const ADAMW_STEP: Kernel<AdamParams> = Kernel::new(ADAMW, "adamw_step");
const ADAMW_STEP4: Kernel<AdamParams> = Kernel::new(ADAMW, "adamw_step4");
const SUMSQ_PARTIAL: Kernel<PartialParams> = Kernel::new(CLIP, "sumsq_partial");
const CLIP_SCALE: Kernel<ScaleParams> = Kernel::new(CLIP, "clip_scale");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    ADAMW_STEP.info(),
    ADAMW_STEP4.info(),
    SUMSQ_PARTIAL.info(),
    CLIP_SCALE.info(),
];

/// AdamW's hyper-parameters, as `torch.optim.AdamW` names them.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamWConfig {
    /// Base learning rate (a step may pass its own to `update`).
    pub lr: f64,
    /// Decay of the first-moment average.
    pub beta1: f64,
    /// Decay of the second-moment average.
    pub beta2: f64,
    /// Added to the root of the second moment before dividing.
    pub eps: f64,
    /// Decoupled weight decay: each step multiplies a weight by 1 − lr · weight_decay.
    pub weight_decay: f64,
    /// Clip the global gradient norm to this value before the update.
    pub max_grad_norm: Option<f64>,
}

impl Default for AdamWConfig {
    /// PyTorch's defaults, except the weight decay of 0 that SPEC §4 uses.
    fn default() -> Self {
        AdamWConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            max_grad_norm: None,
        }
    }
}

/// First and second moments of one parameter.
pub struct Moments {
    /// The running mean of the gradient.
    pub m: Tensor,
    /// The running mean of the squared gradient.
    pub v: Tensor,
}

/// AdamW with its state on the device: one `Moments` per parameter name,
/// created at the parameter's first update.
pub struct AdamW {
    /// The hyper-parameters.
    pub config: AdamWConfig,
    /// Number of completed steps (the t of the bias correction).
    pub step: u64,
    /// The moments of every parameter updated so far, by name (checkpoints store them).
    pub state: BTreeMap<String, Moments>,
}

/// One parameter to update: its name (the optimiser-state key), value and gradient.
pub struct ParamGrad<'a> {
    /// The parameter's name, which keys its moments.
    pub name: &'a str,
    /// The parameter, updated in place.
    pub value: &'a Tensor,
    /// Its gradient, of the parameter's shape.
    pub grad: &'a Tensor,
}

impl AdamW {
    /// An optimiser at step 0 with no moments yet.
    pub fn new(config: AdamWConfig) -> AdamW {
        AdamW {
            config,
            step: 0,
            state: BTreeMap::new(),
        }
    }

    /// Applies one update to every parameter in place, at learning rate `lr`
    /// (from a schedule; pass `config.lr` for a constant rate). Returns the
    /// global gradient norm as a 1-element device tensor when clipping is on.
    pub fn update(&mut self, params: &[ParamGrad], lr: f64) -> Result<Option<Tensor>> {
        let Some(first) = params.first() else {
            return Ok(None);
        };
        let ctx = first.value.ctx().clone();
        for p in params {
            if p.value.shape() != p.grad.shape() {
                return Err(shape_err(
                    "AdamW",
                    format!(
                        "parameter {:?} has shape {:?} but its gradient {:?}",
                        p.name,
                        p.value.shape(),
                        p.grad.shape()
                    ),
                ));
            }
            p.value.expect_dtype("AdamW", p.name, DType::F32)?;
        }
        let (scale, norm) = match self.config.max_grad_norm {
            Some(max_norm) => {
                let r = clip_scale(&ctx, params, max_norm as f32)?;
                (r.clone(), Some(r))
            }
            None => (Tensor::full(&ctx, 1.0, &[2]), None),
        };
        self.step += 1;
        let c = &self.config;
        let bias_c1 = 1.0 - c.beta1.powi(self.step as i32);
        let bias_c2 = 1.0 - c.beta2.powi(self.step as i32);
        for p in params {
            let n = p.value.numel();
            let moments = self
                .state
                .entry(p.name.to_string())
                .or_insert_with(|| Moments {
                    m: Tensor::zeros(&ctx, p.value.shape()),
                    v: Tensor::zeros(&ctx, p.value.shape()),
                });
            if moments.m.numel() != n {
                return Err(shape_err(
                    "AdamW",
                    format!(
                        "state of {:?} is {:?}, parameter {:?}",
                        p.name,
                        moments.m.shape(),
                        p.value.shape()
                    ),
                ));
            }
            let (kernel, w) = vec4_or(&[n], &ADAMW_STEP4, &ADAMW_STEP);
            let params = AdamParams {
                n: (n / w) as u32,
                lr: lr as f32,
                beta1: c.beta1 as f32,
                beta2: c.beta2 as f32,
                eps: c.eps as f32,
                weight_decay: c.weight_decay as f32,
                bias_c1: bias_c1 as f32,
                bias_c2: bias_c2 as f32,
            };
            ctx.launch(kernel)
                .label(&format!("adamw {} {:?}", p.name, p.value.shape()))
                .params(&params)
                .bind(&[
                    p.value.buffer(),
                    p.grad.buffer(),
                    moments.m.buffer(),
                    moments.v.buffer(),
                    scale.buffer(),
                ])
                .grid(grid_1d(((n / w) as u32).div_ceil(256)))?;
        }
        Ok(norm.map(|t| t.reshape(&[2]).expect("two elements")))
    }
}

/// [scale, norm] of global-norm clipping, computed on the device.
fn clip_scale(ctx: &Arc<Context>, params: &[ParamGrad], max_norm: f32) -> Result<Tensor> {
    let groups: Vec<u32> = params
        .iter()
        .map(|p| (p.grad.numel() as u32).div_ceil(1024))
        .collect();
    let slots: u32 = groups.iter().sum();
    let partials = Tensor::zeros(ctx, &[slots.max(1) as usize]);
    let mut slot0 = 0;
    for (p, &g) in params.iter().zip(&groups) {
        ctx.launch(&SUMSQ_PARTIAL)
            .label(&format!("grad norm {} {:?}", p.name, p.grad.shape()))
            .params(&PartialParams {
                n: p.grad.numel() as u32,
                slot0,
            })
            .bind(&[p.grad.buffer(), partials.buffer()])
            .grid(grid_1d(g))?;
        slot0 += g;
    }
    let result = Tensor::empty(ctx, &[2], DType::F32);
    ctx.launch(&CLIP_SCALE)
        .label("grad norm scale")
        .params(&ScaleParams { slots, max_norm })
        .bind(&[partials.buffer(), result.buffer()])
        .grid([1, 1, 1])?;
    Ok(result)
}
