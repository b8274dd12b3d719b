//! Backward of the reductions over one axis of x viewed as [outer, n, inner].

/// Sum: every element of a reduced row receives the row's gradient.
pub fn sum_backward(g: &[f32], outer: usize, n: usize, inner: usize) -> Vec<f32> {
    let mut dx = Vec::with_capacity(outer * n * inner);
    for o in 0..outer {
        for _ in 0..n {
            dx.extend_from_slice(&g[o * inner..(o + 1) * inner]);
        }
    }
    dx
}

/// Max: only the first maximal element of each reduced row receives it.
pub fn max_backward(x: &[f32], g: &[f32], outer: usize, n: usize, inner: usize) -> Vec<f32> {
    let mut dx = vec![0f32; outer * n * inner];
    for o in 0..outer {
        for i in 0..inner {
            let at = |a: usize| x[(o * n + a) * inner + i];
            let mut best = 0;
            for a in 1..n {
                if at(a) > at(best) {
                    best = a;
                }
            }
            dx[(o * n + best) * inner + i] = g[o * inner + i];
        }
    }
    dx
}
