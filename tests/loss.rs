//! Loss kernels: terms and gradients against the reference, and the
//! reference gradients against central finite differences in f64.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::loss::{
    cross_entropy_grad, cross_entropy_terms, pointwise_grad, pointwise_terms, Pointwise,
};
use latentact::Tensor;
use latentact_reference::loss as reference;

const KINDS: &[(Pointwise, &str, f64)] = &[
    (Pointwise::L1, "l1", 0.0),
    (Pointwise::SmoothL1 { beta: 1.0 }, "smooth_l1", 1.0),
    (Pointwise::SmoothL1 { beta: 0.3 }, "smooth_l1", 0.3),
    (Pointwise::Mse, "mse", 0.0),
    (Pointwise::BceWithLogits { pos_weight: 5.0 }, "bce", 5.0),
];

fn inputs(n: usize, bce: bool) -> (Vec<f32>, Vec<f32>) {
    let x: Vec<f32> = rand_vec(n, n as u64).iter().map(|v| v * 3.0).collect();
    let t: Vec<f32> = rand_vec(n, n as u64 + 1)
        .iter()
        .map(|&v| {
            if bce {
                (v > 0.3) as i32 as f32
            } else {
                v * 2.0
            }
        })
        .collect();
    (x, t)
}

#[test]
fn pointwise_terms_and_grads_match_reference() {
    let ctx = ctx();
    for &n in &[1usize, 7, 300, 1031] {
        for &(kind, name, param) in KINDS {
            let (x, t) = inputs(n, name == "bce");
            let (xt, tt) = (
                Tensor::from_slice(&ctx, &x, &[n]).unwrap(),
                Tensor::from_slice(&ctx, &t, &[n]).unwrap(),
            );
            let terms = pointwise_terms(&xt, &tt, kind).unwrap().to_vec().unwrap();
            let want: Vec<f32> = x
                .iter()
                .zip(&t)
                .map(|(&a, &b)| reference::pointwise_term(name, a as f64, b as f64, param) as f32)
                .collect();
            assert_close(&format!("{kind:?} terms n={n}"), &terms, &want, 1e-5, 1e-5);
            let up = Tensor::from_slice(&ctx, &[1.7], &[1]).unwrap();
            let g = pointwise_grad(&xt, &tt, kind, &up, 1.0 / n as f32)
                .unwrap()
                .to_vec()
                .unwrap();
            let want: Vec<f32> = reference::pointwise_mean_grad(name, &x, &t, param)
                .iter()
                .map(|v| v * 1.7)
                .collect();
            assert_close(&format!("{kind:?} grad n={n}"), &g, &want, 1e-6, 1e-4);
        }
    }
}

#[test]
fn reference_loss_gradients_match_finite_differences() {
    for &(_, name, param) in KINDS {
        let (x, t) = inputs(9, name == "bce");
        let g = reference::pointwise_mean_grad(name, &x, &t, param);
        for i in 0..x.len() {
            let h = 1e-4f32;
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[i] += h;
            xm[i] -= h;
            let fd = (reference::pointwise_mean(name, &xp, &t, param)
                - reference::pointwise_mean(name, &xm, &t, param))
                / (xp[i] as f64 - xm[i] as f64);
            assert!(
                (fd - g[i] as f64).abs() < 1e-4,
                "{name} element {i}: analytic {} vs fd {fd}",
                g[i]
            );
        }
    }
    let (k, labels, mask) = (5, vec![0u32, 4, 2], vec![1.0f32, 0.0, 1.0]);
    let logits = rand_vec(15, 3);
    let g = reference::cross_entropy_grad(&logits, k, &labels, &mask);
    for i in 0..logits.len() {
        let h = 1e-3f32;
        let (mut lp, mut lm) = (logits.clone(), logits.clone());
        lp[i] += h;
        lm[i] -= h;
        let fd = (reference::cross_entropy(&lp, k, &labels, &mask)
            - reference::cross_entropy(&lm, k, &labels, &mask))
            / (lp[i] as f64 - lm[i] as f64);
        assert!(
            (fd - g[i] as f64).abs() < 1e-5,
            "ce element {i}: analytic {} vs fd {fd}",
            g[i]
        );
    }
}

#[test]
fn masked_cross_entropy_matches_reference() {
    let ctx = ctx();
    for &(n, k) in &[(1usize, 1usize), (7, 5), (33, 130), (180, 512)] {
        let logits: Vec<f32> = rand_vec(n * k, k as u64).iter().map(|v| v * 8.0).collect();
        let labels: Vec<u32> = (0..n).map(|i| ((i * 7 + 3) % k) as u32).collect();
        let mask: Vec<f32> = (0..n).map(|i| if i % 3 == 2 { 0.0 } else { 1.0 }).collect();
        let count: f32 = mask.iter().sum();
        let lt = Tensor::from_slice(&ctx, &logits, &[n, k]).unwrap();
        let lab = Tensor::from_u32(&ctx, &labels, &[n]).unwrap();
        let mt = Tensor::from_slice(&ctx, &mask, &[n]).unwrap();
        let terms = cross_entropy_terms(&lt, &lab, &mt)
            .unwrap()
            .to_vec()
            .unwrap();
        let got = terms.iter().map(|&v| v as f64).sum::<f64>() / count as f64;
        let want = reference::cross_entropy(&logits, k, &labels, &mask);
        assert!(
            (got - want).abs() < 1e-5 * want.abs().max(1.0),
            "ce {n}x{k}: {got} vs {want}"
        );
        let up = Tensor::from_slice(&ctx, &[1.0], &[1]).unwrap();
        let g = cross_entropy_grad(&lt, &lab, &mt, &up, 1.0 / count)
            .unwrap()
            .to_vec()
            .unwrap();
        assert_close(
            &format!("ce grad {n}x{k}"),
            &g,
            &reference::cross_entropy_grad(&logits, k, &labels, &mask),
            1e-6,
            1e-4,
        );
    }
}

#[test]
fn loss_shape_errors_name_the_shapes() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[4, 3]);
    let t = Tensor::zeros(&ctx, &[4]);
    let err = pointwise_terms(&x, &t, Pointwise::Mse)
        .unwrap_err()
        .to_string();
    assert!(err.contains("[4, 3]") && err.contains("[4]"), "{err}");
    let labels = Tensor::from_slice(&ctx, &[0.0; 4], &[4]).unwrap();
    let err = cross_entropy_terms(&x, &labels, &t)
        .unwrap_err()
        .to_string();
    assert!(err.contains("labels") && err.contains("U32"), "{err}");
}
