//! Evaluation metrics of SPEC §6 on the CPU, in f64: MPJPE, PA-MPJPE and
//! contact precision/recall/F1.
//!
//! Joints are row-major `[clips, points, 3]` in metres (points = frames ×
//! joints, flattened); errors come back in centimetres. The similarity
//! transform of PA-MPJPE is found with Horn's closed form (the unit
//! quaternion of the best rotation is the top eigenvector of a symmetric 4×4
//! matrix, found here by cyclic Jacobi) and Umeyama's least-squares scale.
//! This is a different route from the SVD that latentact uses, so the two
//! check each other. Horn's quaternion is always a proper rotation, which is
//! Umeyama's reflection fix for free.

type Mat3 = [[f64; 3]; 3];

fn point(data: &[f32], i: usize) -> [f64; 3] {
    [
        data[3 * i] as f64,
        data[3 * i + 1] as f64,
        data[3 * i + 2] as f64,
    ]
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Mean joint distance of each clip, in cm.
pub fn mpjpe_cm(pred: &[f32], gt: &[f32], clips: usize, points: usize) -> Vec<f64> {
    assert_eq!(pred.len(), clips * points * 3);
    assert_eq!(gt.len(), clips * points * 3);
    (0..clips)
        .map(|c| {
            let total: f64 = (0..points)
                .map(|k| distance(point(pred, c * points + k), point(gt, c * points + k)))
                .sum();
            100.0 * total / points as f64
        })
        .collect()
}

/// Mean joint distance of each frame over all clips and joints, in cm.
pub fn frame_mpjpe_cm(
    pred: &[f32],
    gt: &[f32],
    clips: usize,
    frames: usize,
    joints: usize,
) -> Vec<f64> {
    (0..frames)
        .map(|f| {
            let mut total = 0.0;
            for c in 0..clips {
                for j in 0..joints {
                    let i = (c * frames + f) * joints + j;
                    total += distance(point(pred, i), point(gt, i));
                }
            }
            100.0 * total / (clips * joints) as f64
        })
        .collect()
}

/// A similarity transform: dst ≈ scale · rotation · src + translation.
#[derive(Clone, Copy, Debug)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: Mat3,
    pub translation: [f64; 3],
}

impl Similarity {
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let mut out = [0.0; 3];
        for (a, o) in out.iter_mut().enumerate() {
            *o = self.scale * (r[a][0] * p[0] + r[a][1] * p[1] + r[a][2] * p[2])
                + self.translation[a];
        }
        out
    }
}

/// Least-squares similarity from `src` to `dst` (Horn's rotation, Umeyama's
/// scale). When every source point coincides the scale is 0 and the rotation
/// the identity: every point maps to the target centroid.
pub fn similarity_fit(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Similarity {
    assert_eq!(src.len(), dst.len());
    assert!(!src.is_empty());
    let n = src.len() as f64;
    let centroid = |pts: &[[f64; 3]]| {
        let mut c = [0.0; 3];
        for p in pts {
            for a in 0..3 {
                c[a] += p[a] / n;
            }
        }
        c
    };
    let (ms, md) = (centroid(src), centroid(dst));
    // s[a][b] = Σ src'_a dst'_b over the centred points (Horn's S_ab).
    let mut s = [[0.0; 3]; 3];
    let mut src_sq = 0.0;
    for (p, q) in src.iter().zip(dst) {
        for a in 0..3 {
            src_sq += (p[a] - ms[a]).powi(2);
            for b in 0..3 {
                s[a][b] += (p[a] - ms[a]) * (q[b] - md[b]);
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let horn = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (values, vectors) = symmetric_eigen4(horn);
    let top = (0..4)
        .max_by(|&a, &b| values[a].partial_cmp(&values[b]).unwrap())
        .unwrap();
    let q = [
        vectors[0][top],
        vectors[1][top],
        vectors[2][top],
        vectors[3][top],
    ];
    let rotation = if src_sq > 0.0 {
        quaternion_to_matrix(q)
    } else {
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    };
    // The top eigenvalue is Σ dst'·R src', the numerator of Umeyama's scale.
    let scale = if src_sq > 0.0 {
        values[top] / src_sq
    } else {
        0.0
    };
    let mut translation = [0.0; 3];
    for a in 0..3 {
        let rs = rotation[a][0] * ms[0] + rotation[a][1] * ms[1] + rotation[a][2] * ms[2];
        translation[a] = md[a] - scale * rs;
    }
    Similarity {
        scale,
        rotation,
        translation,
    }
}

/// Rotation matrix of the unit quaternion (w, x, y, z).
pub fn quaternion_to_matrix(q: [f64; 4]) -> Mat3 {
    let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = [q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm];
    [
        [
            w * w + x * x - y * y - z * z,
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (y * x + w * z),
            w * w - x * x + y * y - z * z,
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (z * x - w * y),
            2.0 * (z * y + w * x),
            w * w - x * x - y * y + z * z,
        ],
    ]
}

/// Eigenvalues and eigenvectors (columns) of a symmetric 4×4 matrix by
/// cyclic Jacobi rotations.
pub fn symmetric_eigen4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..100 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for (p, row) in a.iter().enumerate() {
            for (q, &x) in row.iter().enumerate() {
                if p == q {
                    diag += x * x;
                } else {
                    off += x * x;
                }
            }
        }
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (kp, kq) = (row[p], row[q]);
                    row[p] = c * kp - s * kq;
                    row[q] = s * kp + c * kq;
                }
                let (mut ap, mut aq) = (a[p], a[q]);
                for (pk, qk) in ap.iter_mut().zip(aq.iter_mut()) {
                    (*pk, *qk) = (c * *pk - s * *qk, s * *pk + c * *qk);
                }
                (a[p], a[q]) = (ap, aq);
                for row in v.iter_mut() {
                    let (kp, kq) = (row[p], row[q]);
                    row[p] = c * kp - s * kq;
                    row[q] = s * kp + c * kq;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

/// PA-MPJPE of each clip, in cm: one similarity per clip fitted over all of
/// its points, applied to the prediction, then the mean distance.
pub fn pa_mpjpe_cm(pred: &[f32], gt: &[f32], clips: usize, points: usize) -> Vec<f64> {
    (0..clips)
        .map(|c| {
            let src: Vec<[f64; 3]> = (0..points).map(|k| point(pred, c * points + k)).collect();
            let dst: Vec<[f64; 3]> = (0..points).map(|k| point(gt, c * points + k)).collect();
            let sim = similarity_fit(&src, &dst);
            let total: f64 = src
                .iter()
                .zip(&dst)
                .map(|(&p, &q)| distance(sim.apply(p), q))
                .sum();
            100.0 * total / points as f64
        })
        .collect()
}

/// (true positives, false positives, false negatives) of `pred > threshold`
/// against non-zero labels.
pub fn contact_counts(pred: &[f32], threshold: f32, gt: &[u8]) -> (u64, u64, u64) {
    assert_eq!(pred.len(), gt.len());
    let (mut tp, mut fp, mut fn_) = (0, 0, 0);
    for (&p, &g) in pred.iter().zip(gt) {
        match (p > threshold, g != 0) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            (false, false) => {}
        }
    }
    (tp, fp, fn_)
}

/// Precision, recall and F1 from counts; every 0/0 is taken as 0.
pub fn precision_recall_f1(tp: u64, fp: u64, fn_: u64) -> (f64, f64, f64) {
    let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let p = ratio(tp, tp + fp);
    let r = ratio(tp, tp + fn_);
    let f1 = if p + r == 0.0 {
        0.0
    } else {
        2.0 * p * r / (p + r)
    };
    (p, r, f1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horn_recovers_a_quarter_turn_scale_and_shift() {
        // dst = 2 · Rz(90°) · src + (1, 2, 3); Rz(90°) maps x to y and y to −x.
        let src = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let dst: Vec<[f64; 3]> = src
            .iter()
            .map(|p| [1.0 - 2.0 * p[1], 2.0 + 2.0 * p[0], 3.0 + 2.0 * p[2]])
            .collect();
        let sim = similarity_fit(&src, &dst);
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        for (got_row, want_row) in sim.rotation.iter().zip(&want) {
            for (g, w) in got_row.iter().zip(want_row) {
                assert!((g - w).abs() < 1e-12, "{sim:?}");
            }
        }
        assert!((sim.scale - 2.0).abs() < 1e-12);
        for (t, w) in sim.translation.iter().zip([1.0, 2.0, 3.0]) {
            assert!((t - w).abs() < 1e-12);
        }
    }

    #[test]
    fn jacobi_eigen_of_a_known_matrix() {
        // [[2,1],[1,2]] ⊕ diag(5, -1): eigenvalues 1, 3, 5, -1.
        let a = [
            [2.0, 1.0, 0.0, 0.0],
            [1.0, 2.0, 0.0, 0.0],
            [0.0, 0.0, 5.0, 0.0],
            [0.0, 0.0, 0.0, -1.0],
        ];
        let (mut values, _) = symmetric_eigen4(a);
        values.sort_by(|a, b| a.partial_cmp(b).unwrap());
        for (v, w) in values.iter().zip([-1.0, 1.0, 3.0, 5.0]) {
            assert!((v - w).abs() < 1e-12, "{values:?}");
        }
    }

    #[test]
    fn mpjpe_of_a_shift() {
        // Two points per clip, shifted by 3-4-5 cm.
        let gt = [0.0f32; 6];
        let pred = [0.03f32, 0.04, 0.0, 0.03, 0.04, 0.0];
        let e = mpjpe_cm(&pred, &gt, 1, 2);
        assert!((e[0] - 5.0).abs() < 1e-5);
        // A shift is removed by the alignment (gt must not be degenerate).
        let gt = [0.0f32, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0];
        let pred: Vec<f32> = gt
            .chunks(3)
            .flat_map(|p| [p[0] + 0.03, p[1] + 0.04, p[2]])
            .collect();
        assert!(pa_mpjpe_cm(&pred, &gt, 1, 3)[0] < 1e-5);
    }

    #[test]
    fn counts_and_f1_by_hand() {
        let pred = [1.0f32, 1.0, -1.0, -1.0, 1.0];
        let gt = [1u8, 0, 1, 0, 1];
        assert_eq!(contact_counts(&pred, 0.0, &gt), (2, 1, 1));
        let (p, r, f1) = precision_recall_f1(2, 1, 1);
        assert!((p - 2.0 / 3.0).abs() < 1e-15 && (r - 2.0 / 3.0).abs() < 1e-15);
        assert!((f1 - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(precision_recall_f1(0, 0, 3), (0.0, 0.0, 0.0));
    }
}
