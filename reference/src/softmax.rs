//! softmax and log_softmax over the last axis, in f64.
//!
//! The textbook definitions, with the row maximum subtracted so that exp
//! cannot overflow: softmax(x)_i = exp(x_i - m) / sum_j exp(x_j - m) and
//! log_softmax(x)_i = x_i - m - ln(sum_j exp(x_j - m)).

/// softmax over rows of length `n` (the last axis).
pub fn softmax(x: &[f32], n: usize) -> Vec<f32> {
    rows(x, n, false)
}

/// log_softmax over rows of length `n` (the last axis).
pub fn log_softmax(x: &[f32], n: usize) -> Vec<f32> {
    rows(x, n, true)
}

fn rows(x: &[f32], n: usize, log: bool) -> Vec<f32> {
    assert!(
        n > 0 && x.len().is_multiple_of(n),
        "reference: {} values in rows of {n}",
        x.len()
    );
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks(n) {
        let m = row.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
        let sum: f64 = row.iter().map(|&v| (v as f64 - m).exp()).sum();
        for &v in row {
            let shifted = v as f64 - m;
            let y = if log {
                shifted - sum.ln()
            } else {
                shifted.exp() / sum
            };
            out.push(y as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_by_hand() {
        // [0, ln 3]: weights 1 : 3.
        let y = softmax(&[0.0, 3f32.ln(), 5.0], 1);
        assert_eq!(y, vec![1.0, 1.0, 1.0]);
        let y = softmax(&[0.0, 3f32.ln()], 2);
        assert!(
            (y[0] - 0.25).abs() < 1e-7 && (y[1] - 0.75).abs() < 1e-7,
            "{y:?}"
        );
    }

    #[test]
    fn log_softmax_survives_huge_logits() {
        // Without the shift exp(1000) would overflow.
        let y = log_softmax(&[1000.0, 1000.0], 2);
        let want = -(2f32.ln());
        assert!(y.iter().all(|&v| (v - want).abs() < 1e-6), "{y:?}");
    }
}
