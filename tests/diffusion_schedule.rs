//! The cosine schedule against its closed forms (improved DDPM, Nichol &
//! Dhariwal 2021): ᾱ_t = f(t+1)/f(0) until the β clip, monotone from ≈ 1 to
//! ≈ 0; the posterior's mean weights and variance against Gaussian
//! conditioning of (x_{t-1}, x_t) given x0; the DDIM coefficients mapping a
//! noise-free x_t onto the same ε at the previous level; the DDIM timesteps.

use latentact::diffusion::{NoiseSchedule, COSINE_S};

fn f(t: f64, steps: f64) -> f64 {
    ((t / steps + COSINE_S) / (1.0 + COSINE_S) * std::f64::consts::FRAC_PI_2)
        .cos()
        .powi(2)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn alphas_cumprod_follow_the_cosine_closed_form() {
    let s = NoiseSchedule::cosine(1000).unwrap();
    let ab = &s.alphas_cumprod;
    assert_eq!(ab.len(), 1000);
    // Only the last step is clipped (β_998 = 1 - (1/2)² = 0.75 < 0.999).
    for (t, (&a, &beta)) in ab.iter().zip(&s.betas).take(999).enumerate() {
        let want = f(t as f64 + 1.0, 1000.0) / f(0.0, 1000.0);
        assert!((a - want).abs() <= 1e-12 * want, "t {t}: {a} vs {want}");
        assert!(beta < 0.999, "t {t}: beta {beta}");
    }
    assert_eq!(s.betas[999], 0.999);
    assert!(close(ab[999], ab[998] * 0.001, 1e-12));
    // Monotone, from ≈ 1 (ᾱ_0 = 0.99996) to ≈ 0 (ᾱ_999 = 2.4e-9).
    assert!(ab.windows(2).all(|w| w[1] < w[0]));
    assert!(ab[0] > 0.9999 && ab[0] < 1.0, "ᾱ_0 = {}", ab[0]);
    assert!(ab[999] < 1e-8 && ab[999] > 0.0, "ᾱ_999 = {}", ab[999]);
    // Halfway through, the cosine's characteristic ᾱ ≈ f(0.5)/f(0) ≈ 0.49.
    assert!((ab[499] - 0.4938).abs() < 1e-3, "ᾱ_499 = {}", ab[499]);
}

#[test]
fn the_posterior_is_gaussian_conditioning() {
    let s = NoiseSchedule::cosine(1000).unwrap();
    for t in 0..1000 {
        let (ab, abp) = (s.alphas_cumprod[t], s.alphas_cumprod_prev[t]);
        let alpha = 1.0 - s.betas[t];
        assert_eq!(abp, if t == 0 { 1.0 } else { s.alphas_cumprod[t - 1] });
        // x_{t-1} = sqrt(ᾱ_{t-1}) x0 + noise of variance 1 - ᾱ_{t-1};
        // x_t = sqrt(α_t) x_{t-1} + noise of variance β_t. Conditioning x_{t-1}
        // on x_t: weight Cov / Var(x_t) and variance Var - Cov² / Var(x_t).
        let cov = alpha.sqrt() * (1.0 - abp);
        let coef2 = cov / (1.0 - ab);
        let var = (1.0 - abp) - cov * cov / (1.0 - ab);
        let coef1 = abp.sqrt() - coef2 * ab.sqrt();
        assert!(close(s.posterior_mean_coef2[t], coef2, 1e-9), "t {t} coef2");
        assert!(close(s.posterior_mean_coef1[t], coef1, 1e-9), "t {t} coef1");
        assert!(
            (s.posterior_variance[t] - var).abs() <= 1e-9 * s.betas[t],
            "t {t}: variance {} vs {var}",
            s.posterior_variance[t]
        );
        assert!(s.posterior_variance[t] <= s.betas[t]);
        // The sampler's step: the posterior, no noise at t = 0.
        let c = s.ddpm_coefs(t);
        assert_eq!(c.c_x0, s.posterior_mean_coef1[t] as f32);
        assert_eq!(c.sigma == 0.0, t == 0);
    }
    assert_eq!(s.posterior_variance[0], 0.0);
}

#[test]
fn ddim_coefficients_keep_the_noise_direction() {
    let s = NoiseSchedule::cosine(1000).unwrap();
    let ab = &s.alphas_cumprod;
    for (t, prev) in [
        (999, Some(979)),
        (500, Some(480)),
        (20, Some(0)),
        (20, None),
    ] {
        let c = s.ddim_coefs(t, prev, 0.0);
        let abp = prev.map_or(1.0, |p| ab[p]);
        // x_t = sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε  ->  sqrt(ᾱ_p) x0 + sqrt(1 - ᾱ_p) ε.
        let x0_weight = c.c_x0 as f64 + c.c_xt as f64 * ab[t].sqrt();
        let eps_weight = c.c_xt as f64 * (1.0 - ab[t]).sqrt();
        assert!(close(x0_weight, abp.sqrt(), 1e-6), "t {t}: {x0_weight}");
        assert!(
            close(eps_weight, (1.0 - abp).sqrt(), 1e-6),
            "t {t}: {eps_weight}"
        );
        assert_eq!(c.sigma, 0.0);
    }
    // η = 1 over one step is the DDPM posterior.
    for t in [1, 300, 999] {
        let (a, b) = (s.ddim_coefs(t, Some(t - 1), 1.0), s.ddpm_coefs(t));
        for (x, y) in [(a.c_x0, b.c_x0), (a.c_xt, b.c_xt), (a.sigma, b.sigma)] {
            assert!(close(x as f64, y as f64, 1e-5), "t {t}: {a:?} vs {b:?}");
        }
    }
}

#[test]
fn ddim_timesteps_span_the_schedule() {
    let s = NoiseSchedule::cosine(1000).unwrap();
    let ts = s.ddim_timesteps(50).unwrap();
    assert_eq!(ts.len(), 50);
    assert_eq!((ts[0], ts[49]), (0, 999));
    assert!(ts.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 21));
    assert_eq!(
        s.ddim_timesteps(1000).unwrap(),
        (0..1000).collect::<Vec<_>>()
    );
    assert_eq!(s.ddim_timesteps(1).unwrap(), vec![999]);
    assert!(s.ddim_timesteps(0).is_err() && s.ddim_timesteps(1001).is_err());
    assert!(NoiseSchedule::cosine(0).is_err());
}
