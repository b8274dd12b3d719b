//! The EMA codebook of a vector quantiser (InterCode, SPEC §4; the
//! `QuantizeEMAReset` of the official code), its initialisation, dead-code
//! reset and residual-VQ quantize dropout, in plain f64 loops.
//!
//! State per code k: code_sum[k, :] and code_count[k]; the codebook follows
//! from them. One update with batch rows x [N, D] assigned to codes idx [N]:
//!
//! ```text
//! count_b[k]   = #{r : idx[r] = k}            sum_b[k, :] = sum of those rows
//! code_sum     <- mu * code_sum   + (1 - mu) * sum_b
//! code_count   <- mu * code_count + (1 - mu) * count_b
//! codebook[k]  = code_sum[k] / code_count[k]  if code_count[k] >= threshold (1)
//!              = x[r_k]                       otherwise (a dead code)
//! r_k          = bits(seed, offset + k) mod N (the device RNG of `gumbel`; ours)
//!              = k mod N, plus tile noise when N < K (the official `_tile(x)[:K]`)
//! ```
//!
//! Dead codes only get a new codebook row; their sum and count keep decaying
//! (as in the official code), so a code stays "reset every step" until enough
//! rows pick it. Initialisation from the first batch: codebook[k] = x[k mod N],
//! code_sum = codebook, code_count = 1; when N < K the repeated rows get
//! Gaussian noise of std 0.01 / sqrt(D) (Box-Muller from counters
//! offset + 2 (k D + j) and + 1) so the copies differ.

use crate::gumbel::{random_bits, uniform_from_bits};

/// The codebook state, row-major: codebook [K, D], code_sum [K, D], code_count [K].
#[derive(Clone, Debug, PartialEq)]
pub struct EmaState {
    pub codebook: Vec<f32>,
    pub code_sum: Vec<f32>,
    pub code_count: Vec<f32>,
}

/// The row of x [N, D] that dead code k is reset to, by the device RNG (ours).
pub fn reset_row(k: usize, n: usize, seed: u32, offset: u32) -> usize {
    random_bits(seed, offset.wrapping_add(k as u32)) as usize % n
}

/// Which rows dead codes are reset to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reset {
    /// `reset_row`: a row drawn by the device RNG.
    Random,
    /// The official `_tile(x)[:K]`: row k mod N, with the tile's noise when N < K.
    FirstRows,
}

/// Element (code, j) of the official `_tile(x)[:K]`: x[code mod N] plus,
/// when N < K, Gaussian noise of std 0.01 / sqrt(D) from counters
/// offset + 2 (code D + j) and + 1 (the initialisation's rows too).
fn tiled(x: &[f32], [n, d, k]: [usize; 3], code: usize, j: usize, seed: u32, offset: u32) -> f64 {
    let mut v = x[(code % n) * d + j] as f64;
    if n < k {
        let std = 0.01 / (d as f64).sqrt();
        v += std * normal(seed, offset.wrapping_add(2 * (code * d + j) as u32));
    }
    v
}

/// A standard normal from counters c and c + 1 (Box-Muller, in f64).
pub fn normal(seed: u32, c: u32) -> f64 {
    let u1 = uniform_from_bits(random_bits(seed, c));
    let u2 = uniform_from_bits(random_bits(seed, c.wrapping_add(1)));
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The state after the first batch x [N, D] for a codebook of k codes.
pub fn init_codebook(x: &[f32], n: usize, d: usize, k: usize, seed: u32, offset: u32) -> EmaState {
    assert_eq!(x.len(), n * d);
    assert!(n > 0, "reference init_codebook: empty batch");
    let mut codebook = Vec::with_capacity(k * d);
    for code in 0..k {
        for j in 0..d {
            codebook.push(tiled(x, [n, d, k], code, j, seed, offset) as f32);
        }
    }
    EmaState {
        code_sum: codebook.clone(),
        codebook,
        code_count: vec![1.0; k],
    }
}

/// One EMA step; returns the new state and the batch counts count_b.
#[allow(clippy::too_many_arguments)]
pub fn ema_update(
    state: &EmaState,
    x: &[f32],
    n: usize,
    d: usize,
    idx: &[u32],
    mu: f32,
    threshold: f32,
    reset: Reset,
    seed: u32,
    offset: u32,
) -> (EmaState, Vec<u32>) {
    let k = state.code_count.len();
    assert_eq!(state.codebook.len(), k * d);
    assert_eq!(state.code_sum.len(), k * d);
    assert_eq!(x.len(), n * d);
    assert_eq!(idx.len(), n);
    let mut counts = vec![0u32; k];
    let mut sums = vec![0.0f64; k * d];
    for (r, &code) in idx.iter().enumerate() {
        let code = code as usize;
        assert!(code < k, "reference ema_update: index {code} >= K = {k}");
        counts[code] += 1;
        for j in 0..d {
            sums[code * d + j] += x[r * d + j] as f64;
        }
    }
    let mu = mu as f64;
    let mut next = EmaState {
        codebook: vec![0.0; k * d],
        code_sum: vec![0.0; k * d],
        code_count: vec![0.0; k],
    };
    for (code, &batch_count) in counts.iter().enumerate() {
        let count = mu * state.code_count[code] as f64 + (1.0 - mu) * batch_count as f64;
        next.code_count[code] = count as f32;
        let alive = count >= threshold as f64;
        let row = reset_row(code, n, seed, offset);
        for j in 0..d {
            let i = code * d + j;
            let sum = mu * state.code_sum[i] as f64 + (1.0 - mu) * sums[i];
            next.code_sum[i] = sum as f32;
            next.codebook[i] = if alive {
                (sum / count) as f32
            } else {
                match reset {
                    Reset::Random => x[row * d + j],
                    Reset::FirstRows => tiled(x, [n, d, k], code, j, seed, offset) as f32,
                }
            };
        }
    }
    (next, counts)
}

/// How many residual quantizers run for one batch (the official
/// `ResidualVQ`): with probability p only layers 0..=c run, c uniform in
/// 0..q; otherwise all q. `u_drop` and `u_layer` are two uniforms in [0, 1).
pub fn quantize_dropout_cutoff(u_drop: f64, u_layer: f64, q: usize, p: f64) -> usize {
    if u_drop < p {
        ((u_layer * q as f64) as usize).min(q - 1) + 1
    } else {
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// K = 3 codes of D = 2, and a batch of 3 rows.
    fn by_hand() -> (EmaState, [f32; 6]) {
        let state = EmaState {
            codebook: vec![0.0; 6],
            code_sum: vec![1.0, 2.0, 3.0, 4.0, 0.5, 0.5],
            code_count: vec![1.0, 1.0, 0.5],
        };
        (state, [1.0, 0.0, 5.0, 5.0, 3.0, 2.0])
    }

    #[test]
    fn update_by_hand() {
        // Rows 0 and 2 pick code 0, row 1 picks code 2; code 1 gets none.
        let (state, x) = by_hand();
        let (next, counts) =
            ema_update(&state, &x, 3, 2, &[0, 2, 0], 0.5, 1.0, Reset::Random, 7, 0);
        assert_eq!(counts, vec![2, 0, 1]);
        // code 0: sum = 0.5*(1,2) + 0.5*(4,2) = (2.5, 2); count = 0.5 + 1 = 1.5.
        // code 1: sum = (1.5, 2), count 0.5: dead -> a batch row.
        // code 2: sum = 0.5*(0.5,0.5) + 0.5*(5,5) = (2.75, 2.75), count 0.75: dead.
        assert_eq!(next.code_sum, vec![2.5, 2.0, 1.5, 2.0, 2.75, 2.75]);
        assert_eq!(next.code_count, vec![1.5, 0.5, 0.75]);
        assert!((next.codebook[0] - 2.5 / 1.5).abs() < 1e-6);
        assert!((next.codebook[1] - 2.0 / 1.5).abs() < 1e-6);
        for code in [1, 2] {
            let r = reset_row(code, 3, 7, 0);
            assert_eq!(&next.codebook[code * 2..code * 2 + 2], &x[r * 2..r * 2 + 2]);
        }
    }

    #[test]
    fn the_official_reset_takes_row_k() {
        // The same update as above with the official rows: dead codes 1 and 2
        // take rows 1 and 2 (N = 3 >= K = 3, so no noise).
        let (state, x) = by_hand();
        let (next, _) = ema_update(
            &state,
            &x,
            3,
            2,
            &[0, 2, 0],
            0.5,
            1.0,
            Reset::FirstRows,
            7,
            0,
        );
        assert_eq!(&next.codebook[2..6], &x[2..6]);
        // N = 2 < K = 3: code 2 copies row 0 with the tile's noise.
        let (next, _) = ema_update(
            &state,
            &x[..4],
            2,
            2,
            &[0, 0],
            0.5,
            1.0,
            Reset::FirstRows,
            7,
            0,
        );
        for j in 0..2 {
            let diff = next.codebook[4 + j] - x[j];
            assert!(diff != 0.0 && diff.abs() < 0.05, "{diff}");
        }
    }

    #[test]
    fn init_takes_the_first_rows_or_noisy_copies() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let s = init_codebook(&x, 3, 2, 2, 0, 0);
        assert_eq!(s.codebook, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.code_sum, s.codebook);
        assert_eq!(s.code_count, vec![1.0, 1.0]);
        // K = 5 > N = 3: rows 0, 1, 2, 0, 1, each moved by noise ~ 0.007.
        let s = init_codebook(&x, 3, 2, 5, 3, 0);
        for code in 0..5 {
            for j in 0..2 {
                let diff = s.codebook[code * 2 + j] - x[(code % 3) * 2 + j];
                assert!(diff != 0.0 && diff.abs() < 0.05, "{diff}");
            }
        }
        assert_ne!(s.codebook[0..2], s.codebook[6..8]);
    }

    #[test]
    fn dropout_cutoff_by_hand() {
        assert_eq!(quantize_dropout_cutoff(0.5, 0.0, 6, 0.2), 6);
        assert_eq!(quantize_dropout_cutoff(0.1, 0.0, 6, 0.2), 1);
        assert_eq!(quantize_dropout_cutoff(0.1, 0.5, 6, 0.2), 4);
        assert_eq!(quantize_dropout_cutoff(0.1, 0.999, 6, 0.2), 6);
    }
}
