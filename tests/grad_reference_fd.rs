//! The reference backwards of the reductions and of gather/repeat against
//! central finite differences in f64 of their forward definitions (the other
//! families check their references this way in their own grad_* files).

mod common;

use common::rand_vec;
use latentact_reference::{reduce_backward, shape_backward};

/// Central differences of L(x) = sum(g * f(x)) with f given in f64.
fn finite_differences(x: &[f32], g: &[f32], f: impl Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let loss = |x: &[f64]| f(x).iter().zip(g).map(|(y, &g)| y * g as f64).sum::<f64>();
    (0..x.len())
        .map(|i| {
            let (mut up, mut down) = (x64.clone(), x64.clone());
            up[i] += 1e-6;
            down[i] -= 1e-6;
            (loss(&up) - loss(&down)) / 2e-6
        })
        .collect()
}

fn assert_matches(what: &str, analytic: &[f32], fd: &[f64]) {
    for (i, (&a, &f)) in analytic.iter().zip(fd).enumerate() {
        assert!(
            (a as f64 - f).abs() < 1e-6,
            "{what}[{i}]: reference {a} vs finite difference {f}"
        );
    }
}

#[test]
fn sum_and_max_reference_backwards() {
    let (outer, n, inner) = (3, 5, 4);
    let x = rand_vec(outer * n * inner, 1); // distinct values: max is differentiable
    let g = rand_vec(outer * inner, 2);
    let sum = |x: &[f64]| -> Vec<f64> {
        (0..outer * inner)
            .map(|r| {
                (0..n)
                    .map(|a| x[((r / inner) * n + a) * inner + r % inner])
                    .sum()
            })
            .collect()
    };
    let max = |x: &[f64]| -> Vec<f64> {
        (0..outer * inner)
            .map(|r| {
                (0..n)
                    .map(|a| x[((r / inner) * n + a) * inner + r % inner])
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect()
    };
    assert_matches(
        "sum",
        &reduce_backward::sum_backward(&g, outer, n, inner),
        &finite_differences(&x, &g, sum),
    );
    assert_matches(
        "max",
        &reduce_backward::max_backward(&x, &g, outer, n, inner),
        &finite_differences(&x, &g, max),
    );
}

#[test]
fn gather_and_repeat_reference_backwards() {
    let (outer, a, inner) = (2, 5, 3);
    let idx = [4u32, 0, 4, 2, 1, 4];
    let x = rand_vec(outer * a * inner, 3);
    let g = rand_vec(outer * idx.len() * inner, 4);
    let gather = |x: &[f64]| -> Vec<f64> {
        let mut out = Vec::new();
        for o in 0..outer {
            for &k in &idx {
                for i in 0..inner {
                    out.push(x[(o * a + k as usize) * inner + i]);
                }
            }
        }
        out
    };
    assert_matches(
        "gather",
        &shape_backward::gather_backward(&g, outer, a, inner, &idx),
        &finite_differences(&x, &g, gather),
    );

    let (shape, reps) = ([2usize, 3], [2usize, 2]);
    let x = rand_vec(6, 5);
    let g = rand_vec(24, 6);
    let repeat = |x: &[f64]| -> Vec<f64> {
        let mut out = Vec::new();
        for r in 0..shape[0] * reps[0] {
            for c in 0..shape[1] * reps[1] {
                out.push(x[(r % shape[0]) * shape[1] + c % shape[1]]);
            }
        }
        out
    };
    assert_matches(
        "repeat",
        &shape_backward::repeat_backward(&g, &shape, &reps),
        &finite_differences(&x, &g, repeat),
    );
}
