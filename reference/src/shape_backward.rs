//! Backward of the shape ops, written as the transposes of their index maps.

/// dx of numpy.take(x, idx, axis) with x viewed as [outer, a, inner]:
/// every gradient element is added to the x element it was read from.
pub fn gather_backward(g: &[f32], outer: usize, a: usize, inner: usize, idx: &[u32]) -> Vec<f32> {
    let mut dx = vec![0f64; outer * a * inner];
    for o in 0..outer {
        for (j, &k) in idx.iter().enumerate() {
            for i in 0..inner {
                dx[(o * a + k as usize) * inner + i] += g[(o * idx.len() + j) * inner + i] as f64;
            }
        }
    }
    dx.into_iter().map(|v| v as f32).collect()
}

/// dx of x.repeat(reps) for x of `shape` (len(reps) == rank): each tile's
/// gradient is added back onto x.
pub fn repeat_backward(g: &[f32], shape: &[usize], reps: &[usize]) -> Vec<f32> {
    let out_shape: Vec<usize> = shape.iter().zip(reps).map(|(d, r)| d * r).collect();
    let n: usize = shape.iter().product();
    let mut dx = vec![0f64; n];
    let mut index = vec![0usize; out_shape.len()];
    for &v in g {
        let mut off = 0;
        for (d, &i) in index.iter().enumerate() {
            off = off * shape[d] + i % shape[d];
        }
        dx[off] += v as f64;
        for d in (0..out_shape.len()).rev() {
            index[d] += 1;
            if index[d] < out_shape[d] {
                break;
            }
            index[d] = 0;
        }
    }
    dx.into_iter().map(|v| v as f32).collect()
}

/// dx of x[start:end:step] along `axis` for x of `shape`: the gradient of
/// output position j goes to start + j*step, every other element gets 0.
pub fn slice_step_backward(
    g: &[f32],
    shape: &[usize],
    axis: usize,
    start: usize,
    end: usize,
    step: usize,
) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let mut g_shape = shape.to_vec();
    g_shape[axis] = (start..end).step_by(step).count();
    assert_eq!(g.len(), g_shape.iter().product::<usize>());
    let mut dx = vec![0f32; n];
    for (i, &v) in g.iter().enumerate() {
        let mut c = crate::shape::unravel(i, &g_shape);
        c[axis] = start + c[axis] * step;
        dx[crate::shape::ravel(&c, shape)] = v;
    }
    dx
}

/// dx of torch.take_along_dim(x, index, axis) (x of `shape`): each gradient
/// element, of the broadcast shape, is added to the x element it was read
/// from (so x's broadcast axes sum).
pub fn take_along_dim_backward(
    g: &[f32],
    shape: &[usize],
    axis: usize,
    index: &[u32],
    index_shape: &[usize],
) -> Vec<f32> {
    let out_shape = crate::shape::take_along_dim_shape(shape, axis, index_shape);
    let mut dx = vec![0f64; shape.iter().product()];
    for (i, &v) in g.iter().enumerate() {
        dx[crate::shape::take_along_dim_source(i, &out_shape, shape, axis, index, index_shape)] +=
            v as f64;
    }
    dx.into_iter().map(|v| v as f32).collect()
}

/// dx of torch.gather(x, axis, index) (x of `shape`): scatter-add, every
/// gradient element is added to the x element it was read from.
pub fn gather_elements_backward(
    g: &[f32],
    shape: &[usize],
    axis: usize,
    index: &[u32],
    index_shape: &[usize],
) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let mut dx = vec![0f64; n];
    for (i, &v) in g.iter().enumerate() {
        let mut c = crate::shape::unravel(i, index_shape);
        c[axis] = index[i] as usize;
        dx[crate::shape::ravel(&c, shape)] += v as f64;
    }
    dx.into_iter().map(|v| v as f32).collect()
}
