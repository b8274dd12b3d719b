//! AdamW and gradient clipping on the device against the reference, over
//! several steps, at sizes that are not multiples of the 256-wide workgroup.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::optim::adamw::ParamGrad;
use latentact::optim::{AdamW, AdamWConfig};
use latentact::Tensor;
use latentact_reference::adamw as reference;

const ATOL: f32 = 1e-6;
const RTOL: f32 = 1e-5;

fn run(sizes: &[usize], config: AdamWConfig, steps: u64) {
    let ctx = ctx();
    let mut opt = AdamW::new(config.clone());
    let mut host: Vec<Vec<f32>> = sizes
        .iter()
        .enumerate()
        .map(|(i, &n)| rand_vec(n, 7 + i as u64))
        .collect();
    let mut m: Vec<Vec<f32>> = sizes.iter().map(|&n| vec![0.0; n]).collect();
    let mut v = m.clone();
    let values: Vec<Tensor> = host
        .iter()
        .zip(sizes)
        .map(|(h, &n)| Tensor::from_slice(&ctx, h, &[n]).unwrap())
        .collect();
    let names: Vec<String> = (0..sizes.len()).map(|i| format!("p{i}")).collect();
    for t in 1..=steps {
        let mut grads: Vec<Vec<f32>> = sizes
            .iter()
            .enumerate()
            .map(|(i, &n)| {
                rand_vec(n, 1000 * t + i as u64)
                    .iter()
                    .map(|g| g * 3.0)
                    .collect()
            })
            .collect();
        let grad_t: Vec<Tensor> = grads
            .iter()
            .zip(sizes)
            .map(|(g, &n)| Tensor::from_slice(&ctx, g, &[n]).unwrap())
            .collect();
        let pg: Vec<ParamGrad> = (0..sizes.len())
            .map(|i| ParamGrad {
                name: &names[i],
                value: &values[i],
                grad: &grad_t[i],
            })
            .collect();
        let norm = opt.update(&pg, config.lr).unwrap();
        if let Some(max) = config.max_grad_norm {
            let want = reference::clip_grad_norm(&mut grads, max);
            let got = norm.unwrap().to_vec().unwrap();
            assert!(
                (got[1] as f64 - want).abs() < 1e-4 * want.max(1.0),
                "norm {} vs {}",
                got[1],
                want
            );
        }
        for i in 0..sizes.len() {
            let c = &config;
            reference::adamw_step(
                &mut host[i],
                &grads[i],
                &mut m[i],
                &mut v[i],
                t,
                c.lr,
                c.beta1,
                c.beta2,
                c.eps,
                c.weight_decay,
            );
        }
    }
    for i in 0..sizes.len() {
        assert_close(
            &format!("param {i} (n={})", sizes[i]),
            &values[i].to_vec().unwrap(),
            &host[i],
            ATOL,
            RTOL,
        );
        assert_close(
            &format!("m {i}"),
            &opt.state[&names[i]].m.to_vec().unwrap(),
            &m[i],
            ATOL,
            RTOL,
        );
    }
}

#[test]
fn adamw_matches_reference() {
    let c = AdamWConfig {
        lr: 3e-3,
        beta1: 0.9,
        beta2: 0.99,
        eps: 1e-8,
        weight_decay: 0.01,
        max_grad_norm: None,
    };
    run(&[1, 7, 257, 1030, 1024], c, 5);
}

#[test]
fn adamw_with_clipping_matches_reference() {
    // Norm of ~1300 gradients of size ~1.7: clipping to 1 is active.
    let c = AdamWConfig {
        lr: 1e-2,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
        max_grad_norm: Some(1.0),
    };
    run(&[3, 1025, 300], c, 4);
}

#[test]
fn clipping_above_the_norm_changes_nothing() {
    let c = AdamWConfig {
        max_grad_norm: Some(1e6),
        ..AdamWConfig::default()
    };
    run(&[33], c, 2);
}

#[test]
fn mismatched_gradient_is_an_error() {
    let ctx = ctx();
    let p = Tensor::zeros(&ctx, &[4]);
    let g = Tensor::zeros(&ctx, &[5]);
    let mut opt = AdamW::new(AdamWConfig::default());
    let err = opt
        .update(
            &[ParamGrad {
                name: "w",
                value: &p,
                grad: &g,
            }],
            1e-3,
        )
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("\"w\"") && err.contains("[4]") && err.contains("[5]"),
        "{err}"
    );
}
