//! The training side of x0-prediction diffusion: timesteps drawn uniformly
//! per sample (MDM's uniform sampler), x0 noised to x_t by the fused
//! q_sample kernel, and the loss on the predicted x0.

use crate::autograd::{loss, Var};
use crate::diffusion::NoiseSchedule;
use crate::nn::{DeviceRng, HostRng};
use crate::ops::diffusion::{q_sample, Noise};
use crate::runtime::{shape_err, Result, Tensor};

/// `batch` timesteps uniform over 0..steps, from the host generator.
pub fn draw_timesteps(steps: usize, batch: usize, rng: &mut HostRng) -> Vec<u32> {
    (0..batch)
        .map(|_| (rng.next_u64() % steps as u64) as u32)
        .collect()
}

/// A training input: x_t and its timesteps.
pub struct Noised {
    /// The timesteps, `u32 [B]`.
    pub t: Tensor,
    /// x_t = sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε, x0's shape.
    pub x_t: Tensor,
}

/// Noises x0 [B, ...] at timesteps drawn from `host` with ε from `rng`
/// (which advances by 2 counters per element); `table` is
/// `schedule.q_table`.
pub fn noised(
    schedule: &NoiseSchedule,
    table: &Tensor,
    x0: &Tensor,
    host: &mut HostRng,
    rng: &mut DeviceRng,
) -> Result<Noised> {
    let batch = *x0
        .shape()
        .first()
        .ok_or_else(|| shape_err("noised", "x0 needs a batch axis"))?;
    let t = Tensor::from_u32(
        x0.ctx(),
        &draw_timesteps(schedule.steps(), batch, host),
        &[batch],
    )?;
    let (seed, offset) = rng.take(2 * x0.numel());
    let x_t = q_sample(x0, &t, table, Noise::Generator { seed, offset })?;
    Ok(Noised { t, x_t })
}

/// MDM's simple objective for x0-prediction: the mean squared error of the
/// predicted x0 against x0.
pub fn x0_loss(pred: &Var, x0: &Tensor) -> Result<Var> {
    loss::mse(pred, x0)
}
