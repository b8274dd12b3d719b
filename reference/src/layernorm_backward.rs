//! Backward of layer norm over the last axis, in f64, with an f64 forward
//! used by the finite-difference checks.

/// Forward in f64: y = (x - mean) / sqrt(var + eps) * w + b per row of n.
pub fn forward_f64(x: &[f64], n: usize, w: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
    let mut y = Vec::with_capacity(x.len());
    for row in x.chunks(n) {
        let mean = row.iter().sum::<f64>() / n as f64;
        let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        for (j, v) in row.iter().enumerate() {
            y.push((v - mean) / (var + eps).sqrt() * w[j] + b[j]);
        }
    }
    y
}

/// (dx, dweight, dbias) for upstream dy, by the closed form.
pub fn backward(
    x: &[f32],
    dy: &[f32],
    n: usize,
    w: &[f32],
    eps: f64,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut dx = vec![0f32; x.len()];
    let mut dw = vec![0f64; n];
    let mut db = vec![0f64; n];
    for (r, (row, grow)) in x.chunks(n).zip(dy.chunks(n)).enumerate() {
        let row: Vec<f64> = row.iter().map(|&v| v as f64).collect();
        let mean = row.iter().sum::<f64>() / n as f64;
        let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let rstd = 1.0 / (var + eps).sqrt();
        let xhat: Vec<f64> = row.iter().map(|v| (v - mean) * rstd).collect();
        let g: Vec<f64> = (0..n).map(|j| grow[j] as f64 * w[j] as f64).collect();
        let mean_g = g.iter().sum::<f64>() / n as f64;
        let mean_gx = g.iter().zip(&xhat).map(|(a, b)| a * b).sum::<f64>() / n as f64;
        for j in 0..n {
            dx[r * n + j] = (rstd * (g[j] - mean_g - xhat[j] * mean_gx)) as f32;
            dw[j] += grow[j] as f64 * xhat[j];
            db[j] += grow[j] as f64;
        }
    }
    (
        dx,
        dw.into_iter().map(|v| v as f32).collect(),
        db.into_iter().map(|v| v as f32).collect(),
    )
}
