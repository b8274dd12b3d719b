//! Sampling from a trained denoiser on the device: ancestral DDPM over every
//! step, or DDIM over a subset (default 50, η = 0), with classifier-free
//! guidance. The noise (x_T and each step's z) comes from the device RNG
//! stream passed in, so a seed reproduces a sample bit for bit.

use std::sync::Arc;

use crate::autograd::{Tape, Var};
use crate::diffusion::NoiseSchedule;
use crate::nn::{Bound, DeviceRng, Mode, ParamStore};
use crate::ops::diffusion::{normal, sampler_step, Noise, StepCoefs};
use crate::runtime::{shape_err, Context, Result, Tensor};

/// A network that predicts x0 from the noised x_t (MDM predicts x0, not ε).
pub trait Denoiser {
    /// Its parameters (bound to a fresh tape for each evaluation).
    fn params(&self) -> &ParamStore;

    /// The predicted x0 (x_t's shape) for x_t [B, ...] at timesteps `t`
    /// (`u32 [B]`) under `cond` [B, ...], or, with None, the null condition,
    /// which must be what [`CondDropout`](super::CondDropout) gives a
    /// dropped sample (the zero condition).
    fn predict_x0(
        &self,
        p: &Bound,
        x_t: &Var,
        t: &Tensor,
        cond: Option<&Var>,
        mode: &mut Mode,
    ) -> Result<Var>;
}

/// The reverse process.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Ancestral sampling over all T steps (the posterior's variance).
    Ddpm,
    /// DDIM over `steps` evenly spaced timesteps with noise `eta` (0:
    /// deterministic given x_T; 1: DDPM's variance).
    Ddim {
        /// The number of denoiser evaluations (per guidance branch).
        steps: usize,
        /// η.
        eta: f32,
    },
}

/// How to sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplerConfig {
    /// DDPM or DDIM.
    pub method: Method,
    /// The guidance scale s: x0 = uncond + s (cond - uncond). 1 evaluates the
    /// conditional model only; otherwise both branches are evaluated.
    pub guidance: f32,
}

impl Default for SamplerConfig {
    /// DDIM with 50 steps and η = 0, guidance 2.5 (MDM's default scale).
    fn default() -> Self {
        SamplerConfig {
            method: Method::Ddim {
                steps: 50,
                eta: 0.0,
            },
            guidance: 2.5,
        }
    }
}

impl SamplerConfig {
    /// DDIM with `steps` steps, η = 0 and guidance 2.5: the default with
    /// another step count.
    pub fn ddim(steps: usize) -> Self {
        SamplerConfig {
            method: Method::Ddim { steps, eta: 0.0 },
            ..SamplerConfig::default()
        }
    }
}

/// (t, step coefficients) of each reverse step, in order (t descending).
fn plan(schedule: &NoiseSchedule, method: Method) -> Result<Vec<(usize, StepCoefs)>> {
    match method {
        Method::Ddpm => Ok((0..schedule.steps())
            .rev()
            .map(|t| (t, schedule.ddpm_coefs(t)))
            .collect()),
        Method::Ddim { steps, eta } => {
            let ts = schedule.ddim_timesteps(steps)?;
            Ok((0..ts.len())
                .rev()
                .map(|i| {
                    let prev = i.checked_sub(1).map(|j| ts[j]);
                    (ts[i], schedule.ddim_coefs(ts[i], prev, eta as f64))
                })
                .collect())
        }
    }
}

/// Draws samples of `shape` [B, ...] from `denoiser` under `cond` [B, ...]
/// (None: the unconditional model), starting from x_T ~ N(0, I) and drawing
/// every step's noise from `rng` (advanced by what it draws). Runs without
/// gradients and in evaluation mode.
pub fn sample(
    ctx: &Arc<Context>,
    denoiser: &dyn Denoiser,
    schedule: &NoiseSchedule,
    shape: &[usize],
    cond: Option<&Tensor>,
    config: &SamplerConfig,
    rng: &mut DeviceRng,
) -> Result<Tensor> {
    let batch = *shape
        .first()
        .ok_or_else(|| shape_err("sample", "the sample shape needs a batch axis"))?;
    if let Some(c) = cond {
        if c.shape().first() != Some(&batch) {
            return Err(shape_err(
                "sample",
                format!("cond {:?} must have batch {batch}", c.shape()),
            ));
        }
    }
    let n: usize = shape.iter().product();
    let draw = |rng: &mut DeviceRng| {
        let (seed, offset) = rng.take(2 * n);
        Noise::Generator { seed, offset }
    };
    let Noise::Generator { seed, offset } = draw(rng) else {
        unreachable!()
    };
    let mut x = normal(ctx, shape, seed, offset)?;
    // The parameters cannot change while sampling, so each matmul operand
    // packed from one is packed once, not once per step.
    ctx.with_frozen(denoiser.params().tensors.values(), || {
        let mut mode = Mode::eval();
        for (t, coefs) in plan(schedule, config.method)? {
            let tt = Tensor::from_u32(ctx, &vec![t as u32; batch], &[batch])?;
            let tape = Tape::new();
            let p = denoiser.params().bind(&tape);
            let (x0, guided) = tape.no_grad(|| -> Result<_> {
                let xv = tape.constant(x.clone());
                let uncond = |mode: &mut Mode| denoiser.predict_x0(&p, &xv, &tt, None, mode);
                Ok(match cond {
                    None => (uncond(&mut mode)?.value, None),
                    Some(c) => {
                        let cv = tape.constant(c.clone());
                        let x0c = denoiser.predict_x0(&p, &xv, &tt, Some(&cv), &mut mode)?;
                        let guided = if config.guidance == 1.0 {
                            None
                        } else {
                            Some(uncond(&mut mode)?.value)
                        };
                        (x0c.value, guided)
                    }
                })
            })?;
            if x0.shape() != shape {
                return Err(shape_err(
                    "sample",
                    format!("the denoiser gave x0 {:?} for x_t {shape:?}", x0.shape()),
                ));
            }
            // A deterministic step reads no noise and takes none from the stream.
            let noise = if coefs.sigma != 0.0 {
                draw(rng)
            } else {
                Noise::Generator { seed: 0, offset: 0 }
            };
            x = sampler_step(
                &x,
                &x0,
                guided.as_ref().map(|u| (u, config.guidance)),
                coefs,
                noise,
            )?;
        }
        Ok(x)
    })
}
