//! AdamW, as PyTorch's `torch.optim.AdamW` (decoupled weight decay,
//! bias-corrected moments), and global gradient-norm clipping.

/// One AdamW step at 1-based step `t`, in place, in f64.
#[allow(clippy::too_many_arguments)]
pub fn adamw_step(
    param: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    t: u64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    weight_decay: f64,
) {
    for i in 0..param.len() {
        let g = grad[i] as f64;
        let mut w = param[i] as f64;
        w -= lr * weight_decay * w;
        let mi = beta1 * m[i] as f64 + (1.0 - beta1) * g;
        let vi = beta2 * v[i] as f64 + (1.0 - beta2) * g * g;
        m[i] = mi as f32;
        v[i] = vi as f32;
        let m_hat = mi / (1.0 - beta1.powi(t as i32));
        let v_hat = vi / (1.0 - beta2.powi(t as i32));
        param[i] = (w - lr * m_hat / (v_hat.sqrt() + eps)) as f32;
    }
}

/// Scales all gradients so their joint L2 norm is at most `max_norm`
/// (torch.nn.utils.clip_grad_norm_ with its 1e-6); returns the norm before.
pub fn clip_grad_norm(grads: &mut [Vec<f32>], max_norm: f64) -> f64 {
    let norm = grads
        .iter()
        .flatten()
        .map(|&g| (g as f64) * (g as f64))
        .sum::<f64>()
        .sqrt();
    let scale = (max_norm / (norm + 1e-6)).min(1.0);
    for g in grads.iter_mut().flatten() {
        *g = (*g as f64 * scale) as f32;
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_times_sign() {
        // At t=1 the bias-corrected update is g/|g| (up to eps): a step of lr.
        let mut p = vec![1.0f32, -1.0];
        let (mut m, mut v) = (vec![0.0; 2], vec![0.0; 2]);
        adamw_step(
            &mut p,
            &[0.5, -2.0],
            &mut m,
            &mut v,
            1,
            0.1,
            0.9,
            0.999,
            1e-8,
            0.0,
        );
        assert!(
            (p[0] - 0.9).abs() < 1e-6 && (p[1] + 0.9).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn clipping_by_hand() {
        let mut g = vec![vec![3.0f32], vec![4.0]];
        let n = clip_grad_norm(&mut g, 1.0);
        assert!((n - 5.0).abs() < 1e-12);
        assert!((g[0][0] - 0.6).abs() < 1e-6 && (g[1][0] - 0.8).abs() < 1e-6);
    }
}
