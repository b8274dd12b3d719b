//! Matmul gradients: reference backward vs finite differences in f64, and
//! the tape's matmul backward (two more matmuls) vs the reference, for every
//! transpose combination, bias, activation and batching pattern.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::{matmul::matmul_var, Tape};
use latentact::ops::matmul::Activation;
use latentact::Tensor;
use latentact_reference::matmul_backward::{backward, forward_f64, Dims};

fn shapes(d: &Dims) -> (Vec<usize>, Vec<usize>) {
    let mut a = if d.trans_a {
        vec![d.k, d.m]
    } else {
        vec![d.m, d.k]
    };
    let mut b = if d.trans_b {
        vec![d.n, d.k]
    } else {
        vec![d.k, d.n]
    };
    if d.a_batched {
        a.insert(0, d.batch);
    }
    if d.b_batched {
        b.insert(0, d.batch);
    }
    (a, b)
}

fn all_dims() -> Vec<Dims> {
    let mut v = Vec::new();
    for &(batch, m, k, n) in &[
        (1usize, 1usize, 1usize, 1usize),
        (1, 5, 7, 3),
        (3, 17, 9, 6),
        (2, 33, 5, 65),
    ] {
        for ta in [false, true] {
            for tb in [false, true] {
                for (ab, bb) in [(true, true), (true, false), (false, true)] {
                    if batch == 1 && !(ab && bb) {
                        continue;
                    }
                    v.push(Dims {
                        batch,
                        m,
                        k,
                        n,
                        trans_a: ta,
                        trans_b: tb,
                        a_batched: ab || batch == 1,
                        b_batched: bb,
                    });
                }
            }
        }
    }
    v
}

#[test]
fn reference_backward_matches_finite_differences() {
    let d = Dims {
        batch: 2,
        m: 3,
        k: 4,
        n: 2,
        trans_a: true,
        trans_b: false,
        a_batched: true,
        b_batched: false,
    };
    for act in ["none", "relu", "sigmoid", "tanh", "gelu"] {
        let a = rand_vec(24, 1);
        let b = rand_vec(8, 2);
        let bias = rand_vec(2, 3);
        let g = rand_vec(12, 4);
        let (da, db, dbias) = backward(&a, &b, Some(&bias), &g, &d, act);
        let to64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let (a64, b64, c64) = (to64(&a), to64(&b), to64(&bias));
        let loss = |a: &[f64], b: &[f64], c: &[f64]| -> f64 {
            forward_f64(a, b, Some(c), &d, act)
                .iter()
                .zip(&g)
                .map(|(y, &g)| y * g as f64)
                .sum()
        };
        let h = 1e-6;
        let check = |name: &str, analytic: &[f32], which: usize| {
            let base = [&a64, &b64, &c64][which];
            for i in 0..base.len() {
                let mut args = [a64.clone(), b64.clone(), c64.clone()];
                args[which][i] += h;
                let up = loss(&args[0], &args[1], &args[2]);
                args[which][i] -= 2.0 * h;
                let down = loss(&args[0], &args[1], &args[2]);
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - analytic[i] as f64).abs() < 1e-5,
                    "{act} {name}[{i}]: {} vs {fd}",
                    analytic[i]
                );
            }
        };
        check("da", &da, 0);
        check("db", &db, 1);
        check("dbias", &dbias, 2);
    }
}

#[test]
fn tape_matmul_backward_matches_reference() {
    let ctx = ctx();
    for d in all_dims() {
        for act in [
            Activation::None,
            Activation::Relu,
            Activation::Gelu,
            Activation::Tanh,
        ] {
            let (sa, sb) = shapes(&d);
            let a0 = rand_vec(sa.iter().product(), 5);
            let b0 = rand_vec(sb.iter().product(), 6);
            let bias0 = rand_vec(d.n, 7);
            let g0 = rand_vec(d.batch * d.m * d.n, 8);
            let tape = Tape::new();
            let a = tape.leaf(Tensor::from_slice(&ctx, &a0, &sa).unwrap());
            let b = tape.leaf(Tensor::from_slice(&ctx, &b0, &sb).unwrap());
            let bias = tape.leaf(Tensor::from_slice(&ctx, &bias0, &[d.n]).unwrap());
            let y = matmul_var(&a, &b, Some(&bias), d.trans_a, d.trans_b, act).unwrap();
            let grads = tape
                .backward_with(&y, Tensor::from_slice(&ctx, &g0, y.shape()).unwrap())
                .unwrap();
            let (da, db, dbias) = backward(&a0, &b0, Some(&bias0), &g0, &d, act.name());
            let what = format!("{d:?} {act:?}");
            assert_close(
                &format!("da {what}"),
                &grads.get(&a).unwrap().to_vec().unwrap(),
                &da,
                1e-4,
                1e-4,
            );
            assert_close(
                &format!("db {what}"),
                &grads.get(&b).unwrap().to_vec().unwrap(),
                &db,
                1e-4,
                1e-4,
            );
            assert_close(
                &format!("dbias {what}"),
                &grads.get(&bias).unwrap().to_vec().unwrap(),
                &dbias,
                1e-4,
                1e-4,
            );
        }
    }
}
