//! The cosine noise schedule (improved DDPM, Nichol & Dhariwal 2021) and the
//! coefficients derived from it, computed in f64 on the host: the forward
//! process's sqrt(ᾱ_t), sqrt(1 - ᾱ_t), the posterior q(x_{t-1} | x_t, x0)
//! and the DDPM and DDIM reverse steps in the form the fused sampler kernel
//! takes (x_prev = c_x0 x0 + c_xt x_t + sigma z).

use std::sync::Arc;

use crate::ops::diffusion::StepCoefs;
use crate::runtime::{shape_err, Context, Result, Tensor};

/// MDM's (and improved DDPM's) number of diffusion steps.
pub const STEPS: usize = 1000;
/// The cosine schedule's offset s, which keeps β_0 from being vanishingly small.
pub const COSINE_S: f64 = 0.008;
/// β is clipped here so that the last steps stay finite (f(T) = 0).
pub const MAX_BETA: f64 = 0.999;

/// A discrete noise schedule over `steps` steps, t = 0..steps, and its
/// derived quantities (index t of every vector is timestep t).
#[derive(Clone, Debug)]
pub struct NoiseSchedule {
    /// β_t.
    pub betas: Vec<f64>,
    /// ᾱ_t = Π_{k<=t} (1 - β_k).
    pub alphas_cumprod: Vec<f64>,
    /// ᾱ_{t-1}, with ᾱ_{-1} = 1.
    pub alphas_cumprod_prev: Vec<f64>,
    /// The posterior variance β̃_t = β_t (1 - ᾱ_{t-1}) / (1 - ᾱ_t) (0 at t = 0).
    pub posterior_variance: Vec<f64>,
    /// The posterior mean's weight of x0: β_t sqrt(ᾱ_{t-1}) / (1 - ᾱ_t).
    pub posterior_mean_coef1: Vec<f64>,
    /// The posterior mean's weight of x_t: (1 - ᾱ_{t-1}) sqrt(α_t) / (1 - ᾱ_t).
    pub posterior_mean_coef2: Vec<f64>,
}

impl NoiseSchedule {
    /// The cosine schedule over `steps` steps: ᾱ(t) = f(t)/f(0) with f(t) =
    /// cos²(((t/T) + s)/(1 + s) · π/2), s = 0.008, discretised as β_t =
    /// min(1 - ᾱ(t+1)/ᾱ(t), 0.999) (so ᾱ_t = ᾱ(t+1) until the clip).
    pub fn cosine(steps: usize) -> Result<NoiseSchedule> {
        let f = |t: usize| {
            let a = (t as f64 / steps as f64 + COSINE_S) / (1.0 + COSINE_S)
                * std::f64::consts::FRAC_PI_2;
            a.cos().powi(2)
        };
        let betas = (0..steps)
            .map(|t| (1.0 - f(t + 1) / f(t)).min(MAX_BETA))
            .collect();
        NoiseSchedule::from_betas(betas)
    }

    /// The schedule of the given β_t (each in (0, 1]).
    pub fn from_betas(betas: Vec<f64>) -> Result<NoiseSchedule> {
        if betas.is_empty() || betas.iter().any(|&b| !(b > 0.0 && b <= 1.0)) {
            return Err(shape_err(
                "NoiseSchedule",
                "needs at least one step, every beta in (0, 1]",
            ));
        }
        let mut alphas_cumprod = Vec::with_capacity(betas.len());
        let mut prod = 1.0;
        for &b in &betas {
            prod *= 1.0 - b;
            alphas_cumprod.push(prod);
        }
        let alphas_cumprod_prev: Vec<f64> = std::iter::once(1.0)
            .chain(alphas_cumprod[..betas.len() - 1].iter().copied())
            .collect();
        let mut posterior_variance = Vec::with_capacity(betas.len());
        let mut posterior_mean_coef1 = Vec::with_capacity(betas.len());
        let mut posterior_mean_coef2 = Vec::with_capacity(betas.len());
        for t in 0..betas.len() {
            let (b, ab, abp) = (betas[t], alphas_cumprod[t], alphas_cumprod_prev[t]);
            posterior_variance.push(b * (1.0 - abp) / (1.0 - ab));
            posterior_mean_coef1.push(b * abp.sqrt() / (1.0 - ab));
            posterior_mean_coef2.push((1.0 - abp) * (1.0 - b).sqrt() / (1.0 - ab));
        }
        Ok(NoiseSchedule {
            betas,
            alphas_cumprod,
            alphas_cumprod_prev,
            posterior_variance,
            posterior_mean_coef1,
            posterior_mean_coef2,
        })
    }

    /// The number of steps T.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// The forward process's coefficients [T, 2] = (sqrt(ᾱ_t), sqrt(1 - ᾱ_t))
    /// on the device, for `ops::diffusion::q_sample`.
    pub fn q_table(&self, ctx: &Arc<Context>) -> Result<Tensor> {
        let table: Vec<f32> = self
            .alphas_cumprod
            .iter()
            .flat_map(|&ab| [ab.sqrt() as f32, (1.0 - ab).sqrt() as f32])
            .collect();
        Tensor::from_slice(ctx, &table, &[self.steps(), 2])
    }

    /// The ancestral DDPM step from t to t - 1: the posterior mean plus σ z,
    /// σ² the posterior variance (MDM's fixed small variance), and no noise
    /// at t = 0.
    pub fn ddpm_coefs(&self, t: usize) -> StepCoefs {
        StepCoefs {
            c_x0: self.posterior_mean_coef1[t] as f32,
            c_xt: self.posterior_mean_coef2[t] as f32,
            sigma: if t == 0 {
                0.0
            } else {
                self.posterior_variance[t].sqrt() as f32
            },
        }
    }

    /// The DDIM step (Song et al. 2021) from t to `prev` (None: to the data,
    /// ᾱ = 1) with noise η (0: deterministic): with ε̂ = (x_t - sqrt(ᾱ_t) x0)
    /// / sqrt(1 - ᾱ_t), x_prev = sqrt(ᾱ_prev) x0 + sqrt(1 - ᾱ_prev - σ²) ε̂ + σ z,
    /// σ = η sqrt((1 - ᾱ_prev)/(1 - ᾱ_t)) sqrt(1 - ᾱ_t/ᾱ_prev), folded into
    /// weights of x0 and x_t.
    pub fn ddim_coefs(&self, t: usize, prev: Option<usize>, eta: f64) -> StepCoefs {
        let ab = self.alphas_cumprod[t];
        let ab_prev = prev.map_or(1.0, |p| self.alphas_cumprod[p]);
        let sigma = eta * ((1.0 - ab_prev) / (1.0 - ab)).sqrt() * (1.0 - ab / ab_prev).sqrt();
        let dir = (1.0 - ab_prev - sigma * sigma).max(0.0).sqrt();
        let c_xt = dir / (1.0 - ab).sqrt();
        StepCoefs {
            c_x0: (ab_prev.sqrt() - c_xt * ab.sqrt()) as f32,
            c_xt: c_xt as f32,
            sigma: sigma as f32,
        }
    }

    /// `n` timesteps for DDIM, ascending and evenly spaced from 0 to T - 1
    /// (t_i = round(i (T - 1) / (n - 1))), so sampling starts at the
    /// full-noise step; n = 1 gives [T - 1].
    pub fn ddim_timesteps(&self, n: usize) -> Result<Vec<usize>> {
        let steps = self.steps();
        if n == 0 || n > steps {
            return Err(shape_err(
                "ddim_timesteps",
                format!("{n} steps: need 1..={steps}"),
            ));
        }
        if n == 1 {
            return Ok(vec![steps - 1]);
        }
        let stride = (steps - 1) as f64 / (n - 1) as f64;
        Ok((0..n)
            .map(|i| (i as f64 * stride).round() as usize)
            .collect())
    }
}
