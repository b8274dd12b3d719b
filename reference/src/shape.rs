//! Shape ops on the CPU: each output element is located by its full
//! coordinate, which is mapped back to the input coordinate it comes from.
//! Generic over the element type so that f32 and u32 tensors share the loops.

/// Row-major coordinate of flat index `i` in `shape`.
pub(crate) fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut c = vec![0; shape.len()];
    for d in (0..shape.len()).rev() {
        c[d] = i % shape[d];
        i /= shape[d];
    }
    c
}

/// Row-major flat index of coordinate `c` in `shape`.
pub(crate) fn ravel(c: &[usize], shape: &[usize]) -> usize {
    c.iter().zip(shape).fold(0, |acc, (&ci, &d)| acc * d + ci)
}

fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// `out[c] = x[c[perm[0]], ...]` read the other way: output axis i is input
/// axis perm[i]. Returns (data, shape).
pub fn permute<T: Copy>(x: &[T], shape: &[usize], perm: &[usize]) -> (Vec<T>, Vec<usize>) {
    let out_shape: Vec<usize> = perm.iter().map(|&a| shape[a]).collect();
    let out = (0..numel(&out_shape))
        .map(|i| {
            let oc = unravel(i, &out_shape);
            let mut ic = vec![0; shape.len()];
            for (o, &a) in perm.iter().enumerate() {
                ic[a] = oc[o];
            }
            x[ravel(&ic, shape)]
        })
        .collect();
    (out, out_shape)
}

/// Elements with `start <= c[axis] < end`.
pub fn slice<T: Copy>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    start: usize,
    end: usize,
) -> (Vec<T>, Vec<usize>) {
    slice_step(x, shape, axis, start, end, 1)
}

/// x[start:end:step] along `axis`: output position j reads start + j*step
/// (positions below end), as PyTorch's slicing with a positive step.
pub fn slice_step<T: Copy>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    start: usize,
    end: usize,
    step: usize,
) -> (Vec<T>, Vec<usize>) {
    assert!(step > 0 && start <= end && end <= shape[axis]);
    let mut out_shape = shape.to_vec();
    out_shape[axis] = (start..end).step_by(step).count();
    let out = (0..numel(&out_shape))
        .map(|i| {
            let mut c = unravel(i, &out_shape);
            c[axis] = start + c[axis] * step;
            x[ravel(&c, shape)]
        })
        .collect();
    (out, out_shape)
}

/// torch.Tensor.repeat: leading unit axes when `repeats` is longer than the
/// rank, then output coordinate c reads input coordinate c mod size.
pub fn repeat<T: Copy>(x: &[T], shape: &[usize], repeats: &[usize]) -> (Vec<T>, Vec<usize>) {
    let mut in_shape = vec![1; repeats.len() - shape.len()];
    in_shape.extend_from_slice(shape);
    let out_shape: Vec<usize> = in_shape.iter().zip(repeats).map(|(d, r)| d * r).collect();
    let out = (0..numel(&out_shape))
        .map(|i| {
            let c: Vec<usize> = unravel(i, &out_shape)
                .iter()
                .zip(&in_shape)
                .map(|(&c, &d)| c % d)
                .collect();
            x[ravel(&c, &in_shape)]
        })
        .collect();
    (out, out_shape)
}

/// torch.cat: output coordinate along `axis` picks the input whose range
/// contains it.
pub fn concat<T: Copy>(xs: &[(&[T], &[usize])], axis: usize) -> (Vec<T>, Vec<usize>) {
    let mut out_shape = xs[0].1.to_vec();
    out_shape[axis] = xs.iter().map(|(_, s)| s[axis]).sum();
    let out = (0..numel(&out_shape))
        .map(|i| {
            let mut c = unravel(i, &out_shape);
            let mut k = 0;
            while c[axis] >= xs[k].1[axis] {
                c[axis] -= xs[k].1[axis];
                k += 1;
            }
            xs[k].0[ravel(&c, xs[k].1)]
        })
        .collect();
    (out, out_shape)
}

/// numpy.take along `axis`: output shape `shape[..axis] ++ idx_shape ++
/// shape[axis+1..]`. Panics on an out-of-range index (the oracle never clamps).
pub fn gather<T: Copy>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    indices: &[u32],
    idx_shape: &[usize],
) -> (Vec<T>, Vec<usize>) {
    let mut out_shape = shape[..axis].to_vec();
    out_shape.extend_from_slice(idx_shape);
    out_shape.extend_from_slice(&shape[axis + 1..]);
    let ir = idx_shape.len();
    let out = (0..numel(&out_shape))
        .map(|i| {
            let oc = unravel(i, &out_shape);
            let k = ravel(&oc[axis..axis + ir], idx_shape);
            let row = indices[k] as usize;
            assert!(
                row < shape[axis],
                "reference gather: index {row} out of range"
            );
            let mut ic = oc[..axis].to_vec();
            ic.push(row);
            ic.extend_from_slice(&oc[axis + ir..]);
            x[ravel(&ic, shape)]
        })
        .collect();
    (out, out_shape)
}

/// Rows of a [V, D] table.
pub fn embedding<T: Copy>(
    table: &[T],
    vocab: usize,
    dim: usize,
    indices: &[u32],
    idx_shape: &[usize],
) -> (Vec<T>, Vec<usize>) {
    gather(table, &[vocab, dim], 0, indices, idx_shape)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transpose_2x3() {
        let (y, s) = permute(&[1, 2, 3, 4, 5, 6], &[2, 3], &[1, 0]);
        assert_eq!(s, vec![3, 2]);
        assert_eq!(y, vec![1, 4, 2, 5, 3, 6]);
    }

    #[test]
    fn permute_rank3() {
        // x[i][j][k] = 100i + 10j + k, shape [2,3,2]; y = x.permute(2,0,1).
        let x: Vec<u32> = (0..12)
            .map(|f| 100 * (f / 6) + 10 * ((f / 2) % 3) + f % 2)
            .collect();
        let (y, s) = permute(&x, &[2, 3, 2], &[2, 0, 1]);
        assert_eq!(s, vec![2, 2, 3]);
        assert_eq!(y, vec![0, 10, 20, 100, 110, 120, 1, 11, 21, 101, 111, 121]);
    }

    #[test]
    fn slice_middle_axis() {
        let x: Vec<u32> = (0..12).collect(); // [2, 3, 2]
        let (y, s) = slice(&x, &[2, 3, 2], 1, 1, 3);
        assert_eq!(s, vec![2, 2, 2]);
        assert_eq!(y, vec![2, 3, 4, 5, 8, 9, 10, 11]);
    }

    #[test]
    fn repeat_like_torch() {
        // torch.tensor([1, 2]).repeat(2, 2) == [[1, 2, 1, 2], [1, 2, 1, 2]]
        let (y, s) = repeat(&[1, 2], &[2], &[2, 2]);
        assert_eq!(s, vec![2, 4]);
        assert_eq!(y, vec![1, 2, 1, 2, 1, 2, 1, 2]);
    }

    #[test]
    fn concat_columns() {
        let a = [1, 2, 3, 4]; // [2, 2]
        let b = [9, 8]; // [2, 1]
        let (y, s) = concat(&[(&a[..], &[2, 2][..]), (&b[..], &[2, 1][..])], 1);
        assert_eq!(s, vec![2, 3]);
        assert_eq!(y, vec![1, 2, 9, 3, 4, 8]);
    }

    #[test]
    fn gather_middle_axis_with_2d_indices() {
        let x: Vec<u32> = (0..6).collect(); // [1, 3, 2]
        let (y, s) = gather(&x, &[1, 3, 2], 1, &[2, 0, 2, 1], &[2, 2]);
        assert_eq!(s, vec![1, 2, 2, 2]);
        assert_eq!(y, vec![4, 5, 0, 1, 4, 5, 2, 3]);
    }

    #[test]
    fn embedding_rows() {
        let table = [0.0f32, 0.5, 1.0, 1.5, 2.0, 2.5]; // [3, 2]
        let (y, s) = embedding(&table, 3, 2, &[1, 1, 0], &[3]);
        assert_eq!(s, vec![3, 2]);
        assert_eq!(y, vec![1.0, 1.5, 1.0, 1.5, 0.0, 0.5]);
    }
}

/// torch.take_along_dim(x, index, axis): x and index have one rank and off
/// `axis` broadcast against each other (sizes equal or 1); out[c] = x[c'],
/// with c' = c off the axis (0 where x's size is 1) and c'[axis] =
/// index[c''] (c'' = c, 0 where index's size is 1), of the broadcast shape
/// with index's length on the axis. Panics on shapes that do not broadcast
/// and on an out-of-range index.
pub fn take_along_dim<T: Copy>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    index: &[u32],
    index_shape: &[usize],
) -> Vec<T> {
    let out_shape = take_along_dim_shape(shape, axis, index_shape);
    (0..numel(&out_shape))
        .map(|i| x[take_along_dim_source(i, &out_shape, shape, axis, index, index_shape)])
        .collect()
}

/// The flat offset in x (of `shape`) that element i of take_along_dim's
/// output (of `out_shape`) reads.
pub(crate) fn take_along_dim_source(
    i: usize,
    out_shape: &[usize],
    shape: &[usize],
    axis: usize,
    index: &[u32],
    index_shape: &[usize],
) -> usize {
    let c = unravel(i, out_shape);
    // c in a tensor of shape s that broadcasts to out_shape.
    let at = |s: &[usize]| -> Vec<usize> {
        c.iter()
            .zip(s)
            .map(|(&k, &n)| if n == 1 { 0 } else { k })
            .collect()
    };
    let k = index[ravel(&at(index_shape), index_shape)] as usize;
    assert!(
        k < shape[axis],
        "reference take_along_dim: index {k} out of range"
    );
    let mut cx = at(shape);
    cx[axis] = k;
    ravel(&cx, shape)
}

/// The output shape of `take_along_dim`.
pub fn take_along_dim_shape(shape: &[usize], axis: usize, index_shape: &[usize]) -> Vec<usize> {
    assert_eq!(
        shape.len(),
        index_shape.len(),
        "reference take_along_dim: ranks differ"
    );
    (0..shape.len())
        .map(|d| {
            let (a, b) = (shape[d], index_shape[d]);
            if d == axis {
                b
            } else {
                assert!(
                    a == b || a == 1 || b == 1,
                    "reference take_along_dim: axis {d} does not broadcast"
                );
                a.max(b)
            }
        })
        .collect()
}

/// torch.gather(x, axis, index): index has x's rank and index.shape[d] <=
/// shape[d] off `axis`; out[c] = x[c with c[axis] = index[c]], of the shape
/// of index (ONNX GatherElements; torch.take_along_dim when index has x's
/// shape off the axis). Panics on an out-of-range index.
pub fn gather_elements<T: Copy>(
    x: &[T],
    shape: &[usize],
    axis: usize,
    index: &[u32],
    index_shape: &[usize],
) -> Vec<T> {
    assert_eq!(shape.len(), index_shape.len());
    (0..numel(index_shape))
        .map(|i| {
            let mut c = unravel(i, index_shape);
            let k = index[i] as usize;
            assert!(
                k < shape[axis],
                "reference gather_elements: index {k} out of range"
            );
            c[axis] = k;
            x[ravel(&c, shape)]
        })
        .collect()
}
