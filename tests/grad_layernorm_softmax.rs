//! Layer norm and softmax gradients: device backward vs reference backward,
//! reference backward vs central finite differences of an f64 forward.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::{layernorm::layer_norm_var, softmax, Tape};
use latentact::Tensor;
use latentact_reference::{layernorm_backward as ln_ref, softmax_backward as sm_ref};

const EPS: f32 = 1e-5;

#[test]
fn reference_layer_norm_backward_matches_finite_differences() {
    let (rows, n) = (3, 7);
    let x = rand_vec(rows * n, 1);
    let w: Vec<f32> = rand_vec(n, 2).iter().map(|v| v + 1.0).collect();
    let dy = rand_vec(rows * n, 3);
    let (dx, dw, db) = ln_ref::backward(&x, &dy, n, &w, EPS as f64);
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let w64: Vec<f64> = w.iter().map(|&v| v as f64).collect();
    let b64 = vec![0.3; n];
    let loss = |x: &[f64], w: &[f64], b: &[f64]| -> f64 {
        ln_ref::forward_f64(x, n, w, b, EPS as f64)
            .iter()
            .zip(&dy)
            .map(|(y, &g)| y * g as f64)
            .sum()
    };
    let h = 1e-6;
    for i in 0..x.len() {
        let (mut p, mut m) = (x64.clone(), x64.clone());
        p[i] += h;
        m[i] -= h;
        let fd = (loss(&p, &w64, &b64) - loss(&m, &w64, &b64)) / (2.0 * h);
        assert!(
            (fd - dx[i] as f64).abs() < 1e-5,
            "dx[{i}] {} vs {fd}",
            dx[i]
        );
    }
    for j in 0..n {
        let (mut p, mut m) = (w64.clone(), w64.clone());
        p[j] += h;
        m[j] -= h;
        let fd = (loss(&x64, &p, &b64) - loss(&x64, &m, &b64)) / (2.0 * h);
        assert!(
            (fd - dw[j] as f64).abs() < 1e-5,
            "dw[{j}] {} vs {fd}",
            dw[j]
        );
        let (mut p, mut m) = (b64.clone(), b64.clone());
        p[j] += h;
        m[j] -= h;
        let fd = (loss(&x64, &w64, &p) - loss(&x64, &w64, &m)) / (2.0 * h);
        assert!(
            (fd - db[j] as f64).abs() < 1e-5,
            "db[{j}] {} vs {fd}",
            db[j]
        );
    }
}

#[test]
fn device_layer_norm_backward_matches_reference() {
    let ctx = ctx();
    for &(rows, n) in &[(1usize, 1usize), (5, 7), (30, 33), (64, 128), (7, 513)] {
        for with_affine in [false, true] {
            let x = rand_vec(rows * n, (rows * n) as u64);
            let w: Vec<f32> = if with_affine {
                rand_vec(n, 9).iter().map(|v| v + 1.0).collect()
            } else {
                vec![1.0; n]
            };
            let dy = rand_vec(rows * n, 11);
            let tape = Tape::new();
            let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &[rows, n]).unwrap());
            let wv = tape.leaf(Tensor::from_slice(&ctx, &w, &[n]).unwrap());
            let bv = tape.leaf(Tensor::from_slice(&ctx, &rand_vec(n, 12), &[n]).unwrap());
            let y = if with_affine {
                layer_norm_var(&xv, Some(&wv), Some(&bv), EPS)
            } else {
                layer_norm_var(&xv, None, None, EPS)
            }
            .unwrap();
            let grads = tape
                .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[rows, n]).unwrap())
                .unwrap();
            let (dx, dw, db) = ln_ref::backward(&x, &dy, n, &w, EPS as f64);
            let what = format!("{rows}x{n} affine={with_affine}");
            // n = 1: the row is constant, xhat = 0 and dx is 0 up to rounding.
            assert_close(
                &format!("dx {what}"),
                &grads.get(&xv).unwrap().to_vec().unwrap(),
                &dx,
                1e-4,
                1e-3,
            );
            if with_affine {
                assert_close(
                    &format!("dw {what}"),
                    &grads.get(&wv).unwrap().to_vec().unwrap(),
                    &dw,
                    1e-4,
                    1e-4,
                );
                assert_close(
                    &format!("db {what}"),
                    &grads.get(&bv).unwrap().to_vec().unwrap(),
                    &db,
                    1e-4,
                    1e-4,
                );
            } else {
                assert!(grads.get(&wv).is_none());
            }
        }
    }
}

#[test]
fn reference_softmax_backward_matches_finite_differences() {
    let n = 6;
    let x = rand_vec(2 * n, 4);
    let dy = rand_vec(2 * n, 5);
    for log in [false, true] {
        let dx = sm_ref::backward(&x, &dy, n, log);
        let x64: Vec<f64> = x.iter().map(|&v| v as f64 * 2.0 / 2.0).collect();
        let loss = |x: &[f64]| -> f64 {
            sm_ref::softmax_f64(x, n, log)
                .iter()
                .zip(&dy)
                .map(|(y, &g)| y * g as f64)
                .sum()
        };
        for i in 0..x.len() {
            let (mut p, mut m) = (x64.clone(), x64.clone());
            p[i] += 1e-6;
            m[i] -= 1e-6;
            let fd = (loss(&p) - loss(&m)) / 2e-6;
            assert!(
                (fd - dx[i] as f64).abs() < 1e-6,
                "log={log} dx[{i}] {} vs {fd}",
                dx[i]
            );
        }
    }
}

#[test]
fn device_softmax_backward_matches_reference() {
    let ctx = ctx();
    for &(rows, n) in &[(1usize, 1usize), (3, 7), (30, 30), (4, 1000)] {
        for log in [false, true] {
            let x: Vec<f32> = rand_vec(rows * n, n as u64)
                .iter()
                .map(|v| v * 4.0)
                .collect();
            let dy = rand_vec(rows * n, 21);
            let tape = Tape::new();
            let xv = tape.leaf(Tensor::from_slice(&ctx, &x, &[rows, n]).unwrap());
            let y = if log {
                softmax::log_softmax(&xv)
            } else {
                softmax::softmax(&xv)
            }
            .unwrap();
            let grads = tape
                .backward_with(&y, Tensor::from_slice(&ctx, &dy, &[rows, n]).unwrap())
                .unwrap();
            assert_close(
                &format!("{rows}x{n} log={log}"),
                &grads.get(&xv).unwrap().to_vec().unwrap(),
                &sm_ref::backward(&x, &dy, n, log),
                1e-5,
                1e-4,
            );
        }
    }
}
