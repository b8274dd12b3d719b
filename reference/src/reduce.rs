//! Reductions over one axis (sum, mean, max with argmax), in f64.
//!
//! For each output multi-index (the input's index with `axis` removed), walk
//! the axis and read the input at the row-major offset of the full index.

/// The reduced tensor with `axis` removed from the shape (the caller
/// re-inserts a size-1 axis for keepdim). For "max" the second vector holds
/// the first index of the maximum along the axis; it is empty otherwise.
pub fn reduce(
    x: &[f32],
    shape: &[usize],
    axis: usize,
    op: &str,
) -> (Vec<f32>, Vec<u32>, Vec<usize>) {
    assert!(axis < shape.len(), "reference: axis {axis} out of range");
    assert_eq!(x.len(), shape.iter().product::<usize>());
    let out_shape: Vec<usize> = shape
        .iter()
        .enumerate()
        .filter(|&(d, _)| d != axis)
        .map(|(_, &s)| s)
        .collect();
    let count: usize = out_shape.iter().product();
    let mut values = Vec::with_capacity(count);
    let mut indices = Vec::new();
    let mut out_index = vec![0usize; out_shape.len()];
    for _ in 0..count {
        // Full input index: the output index with the axis coordinate inserted.
        let at = |k: usize| -> usize {
            let mut full = out_index.clone();
            full.insert(axis, k);
            full.iter().zip(shape).fold(0, |off, (&i, &s)| off * s + i)
        };
        let n = shape[axis];
        match op {
            "sum" | "mean" => {
                let s: f64 = (0..n).map(|k| x[at(k)] as f64).sum();
                let v = if op == "mean" { s / n as f64 } else { s };
                values.push(v as f32);
            }
            "max" => {
                let mut best = 0;
                for k in 1..n {
                    if x[at(k)] > x[at(best)] {
                        best = k;
                    }
                }
                values.push(x[at(best)]);
                indices.push(best as u32);
            }
            _ => panic!("reference: unknown reduction {op}"),
        }
        increment(&mut out_index, &out_shape);
    }
    (values, indices, out_shape)
}

fn increment(index: &mut [usize], shape: &[usize]) {
    for d in (0..shape.len()).rev() {
        index[d] += 1;
        if index[d] < shape[d] {
            return;
        }
        index[d] = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // x = [[[1, 2], [3, 4], [5, 0]]]: shape [1, 3, 2]
    const X: [f32; 6] = [1.0, 2.0, 3.0, 4.0, 5.0, 0.0];

    #[test]
    fn sum_and_mean_by_hand() {
        let (v, i, s) = reduce(&X, &[1, 3, 2], 1, "sum");
        assert_eq!((v, i, s), (vec![9.0, 6.0], vec![], vec![1, 2]));
        let (v, _, s) = reduce(&X, &[1, 3, 2], 2, "mean");
        assert_eq!((v, s), (vec![1.5, 3.5, 2.5], vec![1, 3]));
    }

    #[test]
    fn max_keeps_first_index_of_ties() {
        let (v, i, _) = reduce(&X, &[1, 3, 2], 1, "max");
        assert_eq!((v, i), (vec![5.0, 4.0], vec![2, 1]));
        let (v, i, _) = reduce(&[2.0, 7.0, 7.0, 1.0], &[4], 0, "max");
        assert_eq!((v, i), (vec![7.0], vec![1]));
    }
}
