//! The diffusion kernels on the tape. Both are linear in their float inputs,
//! so an input's gradient is the output's gradient times its coefficient:
//! per row for the forward process (sqrt(ᾱ_t) and sqrt(1 − ᾱ_t)), scalars
//! for the reverse step. Training never differentiates them (the denoiser's
//! predicted x0 is what is trained, and x_t enters the tape as a constant);
//! `kernel run --backward` does, so that they are checked like every op.

use crate::autograd::Var;
use crate::ops::diffusion::{self as dk, Noise, StepCoefs};
use crate::ops::elementwise as ew;
use crate::ops::shape;
use crate::runtime::{Result, Tensor};

/// The noise of a call: the caller's (a tape variable, differentiated), or
/// the device generator's.
pub enum TapeNoise<'a> {
    /// Standard normals given as an input, with x0's element count.
    Given(&'a Var),
    /// The device RNG (`ops::diffusion::Noise::Generator`).
    Generator {
        /// The stream.
        seed: u32,
        /// The first counter.
        offset: u32,
    },
}

impl TapeNoise<'_> {
    fn kernel_noise(&self) -> Noise<'_> {
        match self {
            TapeNoise::Given(v) => Noise::Given(&v.value),
            TapeNoise::Generator { seed, offset } => Noise::Generator {
                seed: *seed,
                offset: *offset,
            },
        }
    }
}

/// x_t = sqrt(ᾱ_t) x0 + sqrt(1 − ᾱ_t) ε (`ops::diffusion::q_sample`), with
/// x0 and a given ε differentiated; `t` is `u32 [B]`, `table` the schedule's
/// [steps, 2] coefficients.
pub fn q_sample(x0: &Var, t: &Tensor, table: &Tensor, noise: TapeNoise) -> Result<Var> {
    let y = dk::q_sample(&x0.value, t, table, noise.kernel_noise())?;
    // The rows' coefficients [B, 1, .., 1], t clamped to the table as the
    // kernel clamps it.
    let last = table.shape()[0] as u32 - 1;
    let rows: Vec<u32> = t.to_vec_u32()?.iter().map(|&s| s.min(last)).collect();
    let rows = Tensor::from_u32(x0.value.ctx(), &rows, &[rows.len()])?;
    let coefs = shape::gather(table, 0, &rows)?;
    let mut row_shape = vec![1; x0.value.rank()];
    row_shape[0] = rows.numel();
    let signal = shape::slice(&coefs, 1, 0, 1)?.reshape(&row_shape)?;
    let spread = shape::slice(&coefs, 1, 1, 2)?.reshape(&row_shape)?;
    let mut inputs = vec![x0];
    if let TapeNoise::Given(z) = noise {
        inputs.push(z);
    }
    let z_shape = inputs.get(1).map(|z| z.shape().to_vec());
    Ok(x0.tape().record(
        "q_sample",
        &inputs,
        y,
        Box::new(move |g| {
            let mut grads = vec![Some(ew::mul(g, &signal)?)];
            if let Some(z_shape) = &z_shape {
                grads.push(Some(ew::mul(g, &spread)?.reshape(z_shape)?));
            }
            Ok(grads)
        }),
    ))
}

/// One reverse step (`ops::diffusion::sampler_step`): x_prev = c_x0 x0 +
/// c_xt x_t + sigma ε, with x0 = uncond + s (x0 − uncond) when
/// `guided = Some((uncond, s))`. Every float input is differentiated.
pub fn sampler_step(
    x_t: &Var,
    x0: &Var,
    guided: Option<(&Var, f32)>,
    coefs: StepCoefs,
    noise: TapeNoise,
) -> Result<Var> {
    let y = dk::sampler_step(
        &x_t.value,
        &x0.value,
        guided.map(|(u, s)| (&u.value, s)),
        coefs,
        noise.kernel_noise(),
    )?;
    let guidance = guided.map(|(_, s)| s);
    // Each input's weight in x_prev.
    let mut inputs = vec![x_t, x0];
    let mut weights = vec![coefs.c_xt, coefs.c_x0 * guidance.unwrap_or(1.0)];
    let mut shapes = vec![x_t.shape().to_vec(), x0.shape().to_vec()];
    if let Some((u, s)) = guided {
        inputs.push(u);
        weights.push(coefs.c_x0 * (1.0 - s));
        shapes.push(u.shape().to_vec());
    }
    if let TapeNoise::Given(z) = noise {
        inputs.push(z);
        weights.push(coefs.sigma);
        shapes.push(z.shape().to_vec());
    }
    Ok(x_t.tape().record(
        "sampler_step",
        &inputs,
        y,
        Box::new(move |g| {
            weights
                .iter()
                .zip(&shapes)
                .map(|(&w, shape)| Ok(Some(ew::unary(g, ew::Unary::MulScalar(w))?.reshape(shape)?)))
                .collect()
        }),
    ))
}
