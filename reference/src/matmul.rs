//! Batched matrix multiply on the CPU: out = act(op(a) @ op(b) + bias), with
//! op an optional transpose of the last two axes. A plain triple loop with an
//! f64 accumulator, so it is more accurate than the f32 kernels it checks.
//!
//! Shapes: a is [..batch, M, K] ([..batch, K, M] when `trans_a`), b is
//! [..batch, K, N] ([..batch, N, K] when `trans_b`). The batch axes of a and b
//! are equal, or one of them has none (that operand is shared by every batch,
//! e.g. the weight of a linear layer). bias, when given, has N elements and is
//! added to every row. The result is [..batch, M, N].

/// Activation by name: "none", "relu", "gelu" (tanh approximation),
/// "sigmoid", "tanh".
pub fn activate(name: &str, x: f64) -> f64 {
    match name {
        "none" => x,
        "relu" => x.max(0.0),
        "gelu" => {
            let c = (2.0 / std::f64::consts::PI).sqrt();
            0.5 * x * (1.0 + (c * (x + 0.044715 * x * x * x)).tanh())
        }
        "sigmoid" => 1.0 / (1.0 + (-x).exp()),
        "tanh" => x.tanh(),
        _ => panic!("reference matmul: unknown activation {name:?}"),
    }
}

/// Returns the output and its shape. Panics on inconsistent shapes (the
/// reference is only ever called with shapes the caller has checked).
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    a: &[f32],
    a_shape: &[usize],
    b: &[f32],
    b_shape: &[usize],
    trans_a: bool,
    trans_b: bool,
    bias: Option<&[f32]>,
    activation: &str,
) -> (Vec<f32>, Vec<usize>) {
    assert!(
        a_shape.len() >= 2 && b_shape.len() >= 2,
        "matmul needs rank >= 2"
    );
    assert_eq!(a.len(), a_shape.iter().product::<usize>(), "a length");
    assert_eq!(b.len(), b_shape.iter().product::<usize>(), "b length");
    let (a_batch, a_mat) = a_shape.split_at(a_shape.len() - 2);
    let (b_batch, b_mat) = b_shape.split_at(b_shape.len() - 2);
    let (m, k) = if trans_a {
        (a_mat[1], a_mat[0])
    } else {
        (a_mat[0], a_mat[1])
    };
    let (k2, n) = if trans_b {
        (b_mat[1], b_mat[0])
    } else {
        (b_mat[0], b_mat[1])
    };
    assert_eq!(k, k2, "inner dimensions");
    let batch_shape: Vec<usize> = if a_batch.is_empty() {
        b_batch.to_vec()
    } else {
        assert!(
            b_batch.is_empty() || b_batch == a_batch,
            "batch dimensions {a_batch:?} vs {b_batch:?}"
        );
        a_batch.to_vec()
    };
    if let Some(bias) = bias {
        assert_eq!(bias.len(), n, "bias length");
    }
    let batches: usize = batch_shape.iter().product();
    let a_step = if a_batch.is_empty() { 0 } else { m * k };
    let b_step = if b_batch.is_empty() { 0 } else { k * n };

    let mut out = vec![0.0f32; batches * m * n];
    for bi in 0..batches {
        let a_mat = &a[bi * a_step..bi * a_step + m * k];
        let b_mat = &b[bi * b_step..bi * b_step + k * n];
        for i in 0..m {
            for j in 0..n {
                let mut sum = 0.0f64;
                for p in 0..k {
                    let x = if trans_a {
                        a_mat[p * m + i]
                    } else {
                        a_mat[i * k + p]
                    };
                    let y = if trans_b {
                        b_mat[j * k + p]
                    } else {
                        b_mat[p * n + j]
                    };
                    sum += x as f64 * y as f64;
                }
                if let Some(bias) = bias {
                    sum += bias[j] as f64;
                }
                out[(bi * m + i) * n + j] = activate(activation, sum) as f32;
            }
        }
    }
    let mut shape = batch_shape;
    shape.extend([m, n]);
    (out, shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_by_two_by_hand() {
        // [1 2; 3 4] @ [5 6; 7 8] = [19 22; 43 50]
        let (c, shape) = matmul(
            &[1., 2., 3., 4.],
            &[2, 2],
            &[5., 6., 7., 8.],
            &[2, 2],
            false,
            false,
            None,
            "none",
        );
        assert_eq!(shape, vec![2, 2]);
        assert_eq!(c, vec![19., 22., 43., 50.]);
    }

    #[test]
    fn transposes_bias_and_relu() {
        // a stored transposed: op(a) = [1 2 3] (1x3); b stored as [N=2, K=3].
        // op(a) @ op(b) = [1*1+2*0+3*1, 1*(-1)+2*(-1)+3*0] = [4, -3]; + bias [1, 1].
        let (c, shape) = matmul(
            &[1., 2., 3.],
            &[3, 1],
            &[1., 0., 1., -1., -1., 0.],
            &[2, 3],
            true,
            true,
            Some(&[1., 1.]),
            "relu",
        );
        assert_eq!(shape, vec![1, 2]);
        assert_eq!(c, vec![5., 0.]);
    }

    #[test]
    fn broadcast_weight_over_batch() {
        // Two batches of a 1x2 row times one shared 2x1 column.
        let (c, shape) = matmul(
            &[1., 2., 3., 4.],
            &[2, 1, 2],
            &[10., 1.],
            &[2, 1],
            false,
            false,
            None,
            "none",
        );
        assert_eq!(shape, vec![2, 1, 1]);
        assert_eq!(c, vec![12., 34.]);
    }

    #[test]
    fn activations_at_known_points() {
        assert_eq!(activate("relu", -2.0), 0.0);
        assert!((activate("sigmoid", 0.0) - 0.5).abs() < 1e-15);
        assert!((activate("tanh", 1.0) - 0.761_594_155_955_764_9).abs() < 1e-12);
        // gelu_tanh(1) = 0.5 * (1 + tanh(sqrt(2/pi) * 1.044715))
        assert!((activate("gelu", 1.0) - 0.841_191_990_608_276_8).abs() < 1e-9);
    }
}
