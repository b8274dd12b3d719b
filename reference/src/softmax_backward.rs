//! Backward of softmax and log-softmax over the last axis, in f64, with f64
//! forwards for the finite-difference checks.

pub fn softmax_f64(x: &[f64], n: usize, log: bool) -> Vec<f64> {
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks(n) {
        let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let z: f64 = row.iter().map(|v| (v - m).exp()).sum();
        for v in row {
            out.push(if log {
                v - m - z.ln()
            } else {
                (v - m).exp() / z
            });
        }
    }
    out
}

/// dx given the input x (not the output: the reference recomputes it) and dy.
pub fn backward(x: &[f32], dy: &[f32], n: usize, log: bool) -> Vec<f32> {
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let p = softmax_f64(&x64, n, false);
    let mut dx = vec![0f32; x.len()];
    for r in 0..x.len() / n {
        let range = r * n..(r + 1) * n;
        // Jacobian-vector product written out: d y_i / d x_j.
        for j in range.clone() {
            let mut s = 0.0;
            for i in range.clone() {
                let kron = (i == j) as i32 as f64;
                let jac = if log {
                    kron - p[j]
                } else {
                    p[i] * (kron - p[j])
                };
                s += dy[i] as f64 * jac;
            }
            dx[j] = s as f32;
        }
    }
    dx
}
