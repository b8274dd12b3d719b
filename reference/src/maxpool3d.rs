//! 3D max pooling with kernel 2 and stride 2 (PyTorch `max_pool3d(x, 2)` with
//! `return_indices=True`): output sizes are floor(D/2), floor(H/2), floor(W/2);
//! the index of each maximum is its flat position z*H*W + y*W + x within the
//! input volume of its (n, c) plane. On ties the first element in (z, y, x)
//! scan order wins.

/// Returns (values, indices, output shape). Panics if a spatial size is < 2.
pub fn maxpool3d(x: &[f32], shape: [usize; 5]) -> (Vec<f32>, Vec<u32>, [usize; 5]) {
    let [n, c, d, h, w] = shape;
    assert_eq!(x.len(), n * c * d * h * w);
    assert!(
        d >= 2 && h >= 2 && w >= 2,
        "reference maxpool3d: volume too small"
    );
    let (od, oh, ow) = (d / 2, h / 2, w / 2);
    let mut values = Vec::new();
    let mut indices = Vec::new();
    for plane in 0..n * c {
        let base = plane * d * h * w;
        for z in 0..od {
            for y in 0..oh {
                for xo in 0..ow {
                    let mut best: Option<(f32, usize)> = None;
                    for dz in 0..2 {
                        for dy in 0..2 {
                            for dx in 0..2 {
                                let flat = ((2 * z + dz) * h + 2 * y + dy) * w + 2 * xo + dx;
                                let v = x[base + flat];
                                if best.is_none_or(|(b, _)| v > b) {
                                    best = Some((v, flat));
                                }
                            }
                        }
                    }
                    let (v, i) = best.unwrap();
                    values.push(v);
                    indices.push(i as u32);
                }
            }
        }
    }
    (values, indices, [n, c, od, oh, ow])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_volume_by_hand() {
        // 3x3x3 volume holding 0..27 except a 100 at (1,0,1) = flat 10:
        // one output (floor 3/2 = 1), max over z,y,x in {0,1}.
        let mut x: Vec<f32> = (0..27).map(|v| v as f32).collect();
        x[10] = 100.0;
        let (v, i, s) = maxpool3d(&x, [1, 1, 3, 3, 3]);
        assert_eq!(s, [1, 1, 1, 1, 1]);
        assert_eq!((v, i), (vec![100.0], vec![10]));
    }

    #[test]
    fn ties_pick_the_first_in_scan_order() {
        let x = vec![5.0; 8];
        let (v, i, _) = maxpool3d(&x, [1, 1, 2, 2, 2]);
        assert_eq!((v, i), (vec![5.0], vec![0]));
    }
}
