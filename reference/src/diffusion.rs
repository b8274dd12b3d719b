//! Diffusion (DDPM / DDIM) in plain Rust: the cosine noise schedule of
//! Nichol & Dhariwal (2021), the forward process q(x_t | x0), the DDPM
//! posterior step, the DDIM step and classifier-free guidance, written from
//! the equations (not from `latentact::diffusion`), in f64.
//!
//! The standard normal draws use the device RNG's bits (`crate::gumbel`):
//!
//! ```text
//! u1 = uniform(bits(seed, offset + 2i)),  u2 = uniform(bits(seed, offset + 2i + 1))
//! z_i = sqrt(-2 ln u1) * cos(2 pi (u2 - 1/2))          (Box-Muller, cosine branch)
//! ```
//!
//! so element i of a draw consumes the two counters offset + 2i and
//! offset + 2i + 1. The angle is centred on 0 so that it lies in (-pi, pi).

use crate::gumbel::{random_bits, uniform_from_bits};

/// Standard normals for elements 0..n of a draw at (seed, offset).
pub fn normal(n: usize, seed: u32, offset: u32) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let c = offset.wrapping_add(2 * i as u32);
            let u1 = uniform_from_bits(random_bits(seed, c));
            let u2 = uniform_from_bits(random_bits(seed, c.wrapping_add(1)));
            (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * (u2 - 0.5)).cos()
        })
        .collect()
}

/// ᾱ_t for t = 0..steps of the cosine schedule: β_t = min(1 - f(t+1)/f(t),
/// max_beta) with f(t) = cos²((t/T + s)/(1 + s) · π/2), ᾱ_t = Π_{k<=t} (1 - β_k).
pub fn cosine_alphas_cumprod(steps: usize, s: f64, max_beta: f64) -> Vec<f64> {
    let f = |t: f64| {
        let a = (t / steps as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2;
        a.cos() * a.cos()
    };
    let mut prod = 1.0;
    (0..steps)
        .map(|t| {
            let beta = (1.0 - f(t as f64 + 1.0) / f(t as f64)).min(max_beta);
            prod *= 1.0 - beta;
            prod
        })
        .collect()
}

/// x_t = sqrt(ᾱ_{t_r}) x0 + sqrt(1 - ᾱ_{t_r}) ε per row r of `rows` rows of
/// length `d`, with ᾱ from `alphas_cumprod` and ε given.
pub fn q_sample(x0: &[f32], t: &[u32], alphas_cumprod: &[f64], eps: &[f64], d: usize) -> Vec<f32> {
    assert_eq!(x0.len(), t.len() * d);
    assert_eq!(eps.len(), x0.len());
    (0..x0.len())
        .map(|i| {
            let ab = alphas_cumprod[t[i / d] as usize];
            (ab.sqrt() * x0[i] as f64 + (1.0 - ab).sqrt() * eps[i]) as f32
        })
        .collect()
}

/// x0 = uncond + scale (cond - uncond), elementwise.
pub fn guided(cond: &[f32], uncond: &[f32], scale: f64) -> Vec<f64> {
    cond.iter()
        .zip(uncond)
        .map(|(&c, &u)| u as f64 + scale * (c as f64 - u as f64))
        .collect()
}

/// One ancestral DDPM step from x_t to x_{t-1} given the predicted x0:
/// the posterior mean
///   μ = β_t sqrt(ᾱ_{t-1}) / (1 - ᾱ_t) · x0 + (1 - ᾱ_{t-1}) sqrt(α_t) / (1 - ᾱ_t) · x_t
/// plus σ z with σ² = β_t (1 - ᾱ_{t-1}) / (1 - ᾱ_t), and no noise at t = 0
/// (ᾱ_{-1} = 1).
pub fn ddpm_step(x_t: &[f32], x0: &[f64], alphas_cumprod: &[f64], t: usize, z: &[f64]) -> Vec<f32> {
    let ab = alphas_cumprod[t];
    let ab_prev = if t == 0 { 1.0 } else { alphas_cumprod[t - 1] };
    let alpha = ab / ab_prev;
    let beta = 1.0 - alpha;
    let c0 = beta * ab_prev.sqrt() / (1.0 - ab);
    let ct = (1.0 - ab_prev) * alpha.sqrt() / (1.0 - ab);
    let sigma = if t == 0 {
        0.0
    } else {
        (beta * (1.0 - ab_prev) / (1.0 - ab)).sqrt()
    };
    (0..x_t.len())
        .map(|i| (c0 * x0[i] + ct * x_t[i] as f64 + sigma * z[i]) as f32)
        .collect()
}

/// One DDIM step (Song et al. 2021, eq. 12) from ᾱ_t to ᾱ_prev given the
/// predicted x0: ε̂ = (x_t - sqrt(ᾱ_t) x0) / sqrt(1 - ᾱ_t), σ = η
/// sqrt((1 - ᾱ_prev)/(1 - ᾱ_t)) sqrt(1 - ᾱ_t/ᾱ_prev), and
///   x_prev = sqrt(ᾱ_prev) x0 + sqrt(1 - ᾱ_prev - σ²) ε̂ + σ z.
pub fn ddim_step(x_t: &[f32], x0: &[f64], ab: f64, ab_prev: f64, eta: f64, z: &[f64]) -> Vec<f32> {
    let sigma = eta * ((1.0 - ab_prev) / (1.0 - ab)).sqrt() * (1.0 - ab / ab_prev).sqrt();
    let dir = (1.0 - ab_prev - sigma * sigma).max(0.0).sqrt();
    (0..x_t.len())
        .map(|i| {
            let eps = (x_t[i] as f64 - ab.sqrt() * x0[i]) / (1.0 - ab).sqrt();
            (ab_prev.sqrt() * x0[i] + dir * eps + sigma * z[i]) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_moments() {
        let z = normal(20_000, 3, 0);
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / z.len() as f64;
        // Standard errors: 0.007 for the mean, 0.01 for the variance.
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.04, "variance {var}");
        // Element i uses counters offset + 2i, offset + 2i + 1.
        assert_eq!(normal(5, 3, 4), z[2..7]);
    }

    #[test]
    fn ddim_with_eta_zero_is_deterministic_and_exact_at_the_end() {
        let ab = cosine_alphas_cumprod(1000, 0.008, 0.999);
        let x_t = [0.3f32, -1.2];
        let x0 = [0.5, 0.25];
        let z = [7.0, 7.0];
        // Into ᾱ_prev = 1 the step returns x0 itself.
        let out = ddim_step(&x_t, &x0, ab[0], 1.0, 0.0, &z);
        assert!((out[0] as f64 - 0.5).abs() < 1e-7 && (out[1] as f64 - 0.25).abs() < 1e-7);
        // DDIM with η = 1 has DDPM's variance for a one-step jump.
        let t = 500;
        let a = ddim_step(&x_t, &x0, ab[t], ab[t - 1], 1.0, &[1.0, 1.0]);
        let b = ddim_step(&x_t, &x0, ab[t], ab[t - 1], 1.0, &[0.0, 0.0]);
        let sigma_ddim = (a[0] - b[0]) as f64;
        let c = ddpm_step(&x_t, &x0, &ab, t, &[1.0, 1.0]);
        let d = ddpm_step(&x_t, &x0, &ab, t, &[0.0, 0.0]);
        let sigma_ddpm = (c[0] - d[0]) as f64;
        assert!(
            (sigma_ddim - sigma_ddpm).abs() < 1e-6,
            "{sigma_ddim} vs {sigma_ddpm}"
        );
        // And the same mean: DDIM at η = 1 is the DDPM posterior.
        assert!((b[0] - d[0]).abs() < 1e-6 && (b[1] - d[1]).abs() < 1e-6);
    }
}
