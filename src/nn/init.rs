//! Parameter initialisation on the host with a small seeded generator
//! (SplitMix64), so the same seed gives the same model everywhere.

/// SplitMix64: tiny, fast and good enough for initialisation.
#[derive(Clone, Debug)]
pub struct HostRng(u64);

impl HostRng {
    /// A generator started at `seed`.
    pub fn new(seed: u64) -> HostRng {
        HostRng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// `n` values uniform in [low, high).
    pub fn uniform_vec(&mut self, n: usize, low: f64, high: f64) -> Vec<f32> {
        (0..n)
            .map(|_| (low + (high - low) * self.uniform()) as f32)
            .collect()
    }

    /// `n` values from N(0, std²).
    pub fn normal_vec(&mut self, n: usize, std: f64) -> Vec<f32> {
        (0..n).map(|_| (std * self.normal()) as f32).collect()
    }
}

/// PyTorch's default for Linear/Conv weights (kaiming_uniform with a = sqrt(5))
/// and biases: both reduce to U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
pub fn pytorch_default(rng: &mut HostRng, n: usize, fan_in: usize) -> Vec<f32> {
    let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
    rng.uniform_vec(n, -bound, bound)
}

/// Xavier/Glorot uniform, PyTorch's init for MultiheadAttention's in_proj.
pub fn xavier_uniform(rng: &mut HostRng, fan_in: usize, fan_out: usize) -> Vec<f32> {
    let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
    rng.uniform_vec(fan_in * fan_out, -bound, bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_in_range() {
        let a = pytorch_default(&mut HostRng::new(3), 1000, 16);
        let b = pytorch_default(&mut HostRng::new(3), 1000, 16);
        assert_eq!(a, b);
        assert!(a.iter().all(|v| v.abs() <= 0.25));
        let mean: f32 = a.iter().sum::<f32>() / 1000.0;
        assert!(mean.abs() < 0.03, "{mean}");
        let n = HostRng::new(9).normal_vec(20000, 2.0);
        let var = n.iter().map(|v| (v * v) as f64).sum::<f64>() / 20000.0;
        assert!((var - 4.0).abs() < 0.2, "{var}");
    }
}
