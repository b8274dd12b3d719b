//! Backward of scaled-dot-product attention the textbook way: build the
//! full probability matrix, then dV = Pᵀ dO, dP = dO Vᵀ,
//! dS = P ∘ (dP − rowsum(dP ∘ P)), dQ = scale dS K, dK = scale dSᵀ Q.
//! f64 throughout; `forward_f64` is the matching forward for finite
//! differences. One (batch, head) slice at a time: q [tq, d], k [tk, d],
//! v [tk, dv], mask [tq, tk] additive (use a large negative to mask out).

pub fn probabilities(
    q: &[f64],
    k: &[f64],
    mask: Option<&[f64]>,
    tq: usize,
    tk: usize,
    d: usize,
    scale: f64,
) -> Vec<f64> {
    let mut p = vec![0f64; tq * tk];
    for i in 0..tq {
        let scores: Vec<f64> = (0..tk)
            .map(|j| {
                scale * (0..d).map(|c| q[i * d + c] * k[j * d + c]).sum::<f64>()
                    + mask.map_or(0.0, |m| m[i * tk + j])
            })
            .collect();
        let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        if m == f64::NEG_INFINITY {
            continue; // fully masked row: no distribution, all zero
        }
        let z: f64 = scores.iter().map(|s| (s - m).exp()).sum();
        for j in 0..tk {
            p[i * tk + j] = (scores[j] - m).exp() / z;
        }
    }
    p
}

#[allow(clippy::too_many_arguments)]
pub fn forward_f64(
    q: &[f64],
    k: &[f64],
    v: &[f64],
    mask: Option<&[f64]>,
    tq: usize,
    tk: usize,
    d: usize,
    dv: usize,
    scale: f64,
) -> Vec<f64> {
    let p = probabilities(q, k, mask, tq, tk, d, scale);
    let mut out = vec![0f64; tq * dv];
    for i in 0..tq {
        for j in 0..tk {
            for c in 0..dv {
                out[i * dv + c] += p[i * tk + j] * v[j * dv + c];
            }
        }
    }
    out
}

/// (dq, dk, dv) of one slice for the upstream gradient `dout` [tq, dv].
#[allow(clippy::too_many_arguments)]
pub fn backward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    mask: Option<&[f32]>,
    dout: &[f32],
    tq: usize,
    tk: usize,
    d: usize,
    dv: usize,
    scale: f64,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let to64 = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
    let (q, k, v, g) = (to64(q), to64(k), to64(v), to64(dout));
    let mask = mask.map(to64);
    let p = probabilities(&q, &k, mask.as_deref(), tq, tk, d, scale);
    let mut dq = vec![0f64; tq * d];
    let mut dk = vec![0f64; tk * d];
    let mut dvv = vec![0f64; tk * dv];
    for i in 0..tq {
        let dp: Vec<f64> = (0..tk)
            .map(|j| (0..dv).map(|c| g[i * dv + c] * v[j * dv + c]).sum())
            .collect();
        let row_dot: f64 = (0..tk).map(|j| dp[j] * p[i * tk + j]).sum();
        for j in 0..tk {
            let pij = p[i * tk + j];
            let ds = pij * (dp[j] - row_dot);
            for c in 0..dv {
                dvv[j * dv + c] += pij * g[i * dv + c];
            }
            for c in 0..d {
                dq[i * d + c] += scale * ds * k[j * d + c];
                dk[j * d + c] += scale * ds * q[i * d + c];
            }
        }
    }
    let f = |x: Vec<f64>| x.into_iter().map(|v| v as f32).collect();
    (f(dq), f(dk), f(dvv))
}
