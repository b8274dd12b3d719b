//! Layer norm over the last axis, in f64, as PyTorch's `layer_norm` with
//! normalized_shape = [n]: mean and biased variance of each row,
//! y = (x - mean) / sqrt(var + eps) * weight + bias.

/// Returns (y, mean per row, rstd = 1 / sqrt(var + eps) per row).
pub fn layer_norm(
    x: &[f32],
    n: usize,
    weight: Option<&[f32]>,
    bias: Option<&[f32]>,
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    assert!(
        n > 0 && x.len().is_multiple_of(n),
        "reference: {} values in rows of {n}",
        x.len()
    );
    let mut y = Vec::with_capacity(x.len());
    let (mut means, mut rstds) = (Vec::new(), Vec::new());
    for row in x.chunks(n) {
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        for (i, &v) in row.iter().enumerate() {
            let w = weight.map_or(1.0, |w| w[i] as f64);
            let b = bias.map_or(0.0, |b| b[i] as f64);
            y.push(((v as f64 - mean) * rstd * w + b) as f32);
        }
        means.push(mean as f32);
        rstds.push(rstd as f32);
    }
    (y, means, rstds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_norm_by_hand() {
        // Row [1, 3]: mean 2, var 1, so y = [-1, 1] / sqrt(1 + eps).
        let (y, mean, rstd) = layer_norm(&[1.0, 3.0], 2, None, None, 0.0);
        assert_eq!((y, mean, rstd), (vec![-1.0, 1.0], vec![2.0], vec![1.0]));
        let (y, _, _) = layer_norm(&[1.0, 3.0], 2, Some(&[2.0, 3.0]), Some(&[0.5, 0.0]), 0.0);
        assert_eq!(y, vec![-1.5, 3.0]);
    }

    #[test]
    fn constant_row_gives_bias() {
        let (y, _, rstd) = layer_norm(&[4.0; 3], 3, None, Some(&[1.0, 2.0, 3.0]), 1e-5);
        assert_eq!(y, vec![1.0, 2.0, 3.0]);
        assert!((rstd[0] - 1.0 / 1e-5f32.sqrt()).abs() < 1.0);
    }
}
