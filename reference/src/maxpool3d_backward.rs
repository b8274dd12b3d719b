//! Gradient of 3D max pooling (kernel 2, stride 2, as `maxpool3d`): each
//! output's gradient goes to the input its index names (the first maximum of
//! its window), everything else gets 0. Written as the scatter-add of the
//! definition; with stride = kernel the windows do not overlap, so no input
//! receives more than one term.

/// dx [N, C, D, H, W] from dy and the forward's indices (both [N, C, D/2,
/// H/2, W/2]; an index is the flat position z*H*W + y*W + x inside its (n, c)
/// input volume).
pub fn maxpool3d_backward(dy: &[f32], indices: &[u32], x_shape: [usize; 5]) -> Vec<f32> {
    let [n, c, d, h, w] = x_shape;
    let per_plane = (d / 2) * (h / 2) * (w / 2);
    assert_eq!(dy.len(), n * c * per_plane);
    assert_eq!(indices.len(), dy.len());
    let volume = d * h * w;
    let mut dx = vec![0.0f32; n * c * volume];
    for (o, (&g, &i)) in dy.iter().zip(indices).enumerate() {
        let plane = o / per_plane;
        assert!((i as usize) < volume, "index {i} outside the volume");
        dx[plane * volume + i as usize] += g;
    }
    dx
}

/// The pooled maxima in f64 (for finite differences of the reference).
pub fn maxpool3d_f64(x: &[f64], shape: [usize; 5]) -> Vec<f64> {
    let [n, c, d, h, w] = shape;
    let mut out = Vec::new();
    for plane in 0..n * c {
        for z in 0..d / 2 {
            for y in 0..h / 2 {
                for xo in 0..w / 2 {
                    let mut best = f64::NEG_INFINITY;
                    for dz in 0..2 {
                        for dy in 0..2 {
                            for dx in 0..2 {
                                let at =
                                    (((plane * d) + 2 * z + dz) * h + 2 * y + dy) * w + 2 * xo + dx;
                                best = best.max(x[at]);
                            }
                        }
                    }
                    out.push(best);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_lands_on_the_indexed_inputs() {
        // One 2x2x3 volume (odd width: column 2 is in no window), one output
        // whose maximum is at flat 4 = (z 0, y 1, x 1).
        let dx = maxpool3d_backward(&[2.5], &[4], [1, 1, 2, 2, 3]);
        let mut want = vec![0.0; 12];
        want[4] = 2.5;
        assert_eq!(dx, want);
    }

    #[test]
    fn planes_are_offset_by_the_volume() {
        // Two planes of 2x2x2: index 7 of plane 1 is flat 15.
        let dx = maxpool3d_backward(&[1.0, -3.0], &[0, 7], [1, 2, 2, 2, 2]);
        let mut want = vec![0.0; 16];
        want[0] = 1.0;
        want[15] = -3.0;
        assert_eq!(dx, want);
    }
}
