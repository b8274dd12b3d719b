//! One axis-angle vector per global orientation: the representative of each
//! rotation that lies nearest a reference, kept continuous over a clip.
//!
//! A rotation by θ about k is also a rotation by θ + 2πn about k, so its
//! axis-angle vectors lie on a line, 2π apart. The data store the one with
//! θ ≤ π (what a MANO fit gives). Hands seen from an egocentric camera sit
//! about 150° from MANO's rest frame (seed-0 demo world: mean 148°, up to
//! 180°), so a small turn across θ = π flips the stored vector to the far
//! side of the line. Averages and regressions of those vectors are then
//! wrong: the per-action mean of the stored vectors is 20–27° off the mean
//! rotation for two of the 19 train actions, and scoring it with the mean
//! rotation instead lowers the lookup's val PA-MPJPE from 0.83 to 0.64 cm
//! (issue 10, docs/model-diagnosis.md item 17).
//!
//! `unwrap_orientations` picks, for frame 0 of a clip, the representative
//! nearest a reference vector, and for each later frame the one nearest the
//! previous frame's. The rotations (and so the skinned hand and every
//! metric) are unchanged; only the numbers a loss or a mean sees are.
//! `mean_rotation` gives the reference: the train clips' mean rotation
//! (the dominant eigenvector of Σ q qᵀ over unit quaternions, which treats q
//! and −q alike).

use glam::{DQuat, DVec3};

use super::trajectory::{self, GLOBAL_ORIENT};

fn to_dvec(v: &[f32]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn to_f32(w: DVec3) -> [f32; 3] {
    [w.x as f32, w.y as f32, w.z as f32]
}

/// The representative of rotation `v` (any axis-angle vector) nearest
/// `reference`.
pub fn nearest_representative(v: [f32; 3], reference: [f32; 3]) -> [f32; 3] {
    let v64 = to_dvec(&v);
    let r = to_dvec(&reference);
    let angle = v64.length();
    if angle < 1e-9 {
        // The identity: its other representatives are 2πn about any axis,
        // so the nearest to `reference` is along it.
        let len = r.length();
        let n = (len / std::f64::consts::TAU).round();
        if n == 0.0 || len < 1e-9 {
            return v;
        }
        return to_f32(r / len * (n * std::f64::consts::TAU));
    }
    let axis = v64 / angle;
    // Representatives: (angle + 2πn) · axis; the nearest to r has its
    // coordinate along the axis nearest r · axis.
    let n = ((r.dot(axis) - angle) / std::f64::consts::TAU).round();
    if n == 0.0 {
        return v;
    }
    to_f32(axis * (angle + n * std::f64::consts::TAU))
}

/// Unwraps the global orientation of every frame of `rows` (clips of
/// `frames` frames, each frame `trajectory::DIM` wide) in place: frame 0
/// nearest `reference`, each later frame nearest the frame before.
pub fn unwrap_orientations(rows: &mut [f32], frames: usize, reference: [f32; 3]) {
    let clip_len = frames * trajectory::DIM;
    if clip_len == 0 {
        return;
    }
    for clip in rows.chunks_exact_mut(clip_len) {
        let mut previous = reference;
        for frame in clip.chunks_exact_mut(trajectory::DIM) {
            let o = &mut frame[GLOBAL_ORIENT];
            let w = nearest_representative([o[0], o[1], o[2]], previous);
            o.copy_from_slice(&w);
            previous = w;
        }
    }
}

/// `unwrap_orientations` around the rows' own `mean_rotation`.
pub fn unwrap_around_mean_rotation(rows: &mut [f32], frames: usize) {
    let reference = mean_rotation(rows);
    unwrap_orientations(rows, frames, reference);
}

fn quat_of(v: &[f32]) -> DQuat {
    let r = to_dvec(v);
    let angle = r.length();
    if angle < 1e-12 {
        DQuat::IDENTITY
    } else {
        DQuat::from_axis_angle(r / angle, angle)
    }
}

/// The mean rotation of the global orientations of every frame of `rows`
/// (width `trajectory::DIM`), as an axis-angle vector with angle ≤ π; zero
/// for no rows.
pub fn mean_rotation(rows: &[f32]) -> [f32; 3] {
    // M = Σ q qᵀ (4×4, sign-free); its top eigenvector by power iteration.
    let mut m = [[0.0f64; 4]; 4];
    let mut count = 0usize;
    for frame in rows.chunks_exact(trajectory::DIM) {
        let q = quat_of(&frame[GLOBAL_ORIENT]).to_array();
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] += q[i] * q[j];
            }
        }
        count += 1;
    }
    if count == 0 {
        return [0.0; 3];
    }
    // Start from the largest diagonal entry's axis: never orthogonal to the
    // top eigenvector of a PSD matrix with a non-zero trace.
    let start = (0..4)
        .max_by(|&a, &b| m[a][a].total_cmp(&m[b][b]))
        .unwrap_or(3);
    let mut x = [0.0f64; 4];
    x[start] = 1.0;
    for _ in 0..200 {
        let mut y = [0.0f64; 4];
        for i in 0..4 {
            y[i] = (0..4).map(|j| m[i][j] * x[j]).sum();
        }
        let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            break;
        }
        y.iter_mut().for_each(|v| *v /= norm);
        let change: f64 = y.iter().zip(&x).map(|(a, b)| (a - b).abs()).sum();
        x = y;
        if change < 1e-13 {
            break;
        }
    }
    let mut q = DQuat::from_array(x).normalize();
    if q.w < 0.0 {
        q = -q; // angle ≤ π
    }
    let (axis, angle) = q.to_axis_angle();
    to_f32(axis * angle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    fn rotation(v: [f32; 3]) -> DQuat {
        quat_of(&v)
    }

    fn same_rotation(a: [f32; 3], b: [f32; 3]) -> bool {
        rotation(a).dot(rotation(b)).abs() > 1.0 - 1e-9
    }

    #[test]
    fn the_representative_is_the_same_rotation_and_nearest_the_reference() {
        // 170° about z, and a reference on the far side of the line (the
        // −190° representative is 20° from it).
        let v = [0.0, 0.0, 170.0f32.to_radians()];
        let reference = [0.0, 0.0, -175.0f32.to_radians()];
        let w = nearest_representative(v, reference);
        assert!(same_rotation(v, w), "{w:?}");
        assert!((w[2] - (-190.0f32).to_radians()).abs() < 1e-5, "{w:?}");
        // A reference on the near side leaves it as it is.
        assert_eq!(nearest_representative(v, [0.0, 0.0, 3.0]), v);
        // Small rotations near a zero reference are untouched.
        assert_eq!(
            nearest_representative([0.1, -0.2, 0.05], [0.0; 3]),
            [0.1, -0.2, 0.05]
        );
    }

    #[test]
    fn a_turn_across_pi_stays_continuous() {
        // A clip turning about x from 160° to 200°: stored with θ ≤ π, the
        // second half flips to −(360° − θ).
        let frames = 9;
        let mut rows = vec![0.0f32; frames * trajectory::DIM];
        let mut truth = Vec::new();
        for t in 0..frames {
            let deg = 160.0 + 5.0 * t as f32;
            let stored = if deg <= 180.0 { deg } else { deg - 360.0 };
            rows[t * trajectory::DIM] = stored.to_radians();
            rows[t * trajectory::DIM + 50] = 0.5; // other dims are left alone
            truth.push(deg.to_radians());
        }
        let before = rows.clone();
        unwrap_orientations(&mut rows, frames, [PI * 0.9, 0.0, 0.0]);
        for t in 0..frames {
            let f = &rows[t * trajectory::DIM..(t + 1) * trajectory::DIM];
            assert!(
                (f[0] - truth[t]).abs() < 1e-5,
                "frame {t}: {} vs {}",
                f[0],
                truth[t]
            );
            assert!(same_rotation([f[0], f[1], f[2]], {
                let b = &before[t * trajectory::DIM..];
                [b[0], b[1], b[2]]
            }));
            assert_eq!(f[50], 0.5);
        }
    }

    #[test]
    fn the_mean_rotation_ignores_which_side_a_vector_is_stored_on() {
        // Rotations of 175° and 185° about y (stored as 175° and −175°):
        // their mean is 180° about y, where the vector mean is zero.
        let mut rows = vec![0.0f32; 2 * trajectory::DIM];
        rows[1] = 175.0f32.to_radians();
        rows[trajectory::DIM + 1] = -175.0f32.to_radians();
        let m = mean_rotation(&rows);
        assert!(same_rotation(m, [0.0, PI, 0.0]), "{m:?}");
        // And of rotations near the identity, close to the vector mean.
        let mut rows = vec![0.0f32; 2 * trajectory::DIM];
        rows[0] = 0.1;
        rows[trajectory::DIM] = 0.3;
        let m = mean_rotation(&rows);
        assert!((m[0] - 0.2).abs() < 1e-6 && m[1].abs() < 1e-9, "{m:?}");
        assert_eq!(mean_rotation(&[]), [0.0; 3]);
    }
}
