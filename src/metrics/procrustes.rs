//! Umeyama's least-squares similarity transform (scale, rotation,
//! translation) between two point sets, as PA-MPJPE uses it: centre both
//! sets, take the SVD of the 3×3 cross-covariance, fix a reflection by
//! flipping the smallest singular direction, and fit the scale.
//!
//! The fit works from `Moments` (centroids, cross-covariance, variance) so
//! that the device can reduce a clip's points to 20 numbers and the host only
//! does the tiny SVD.

use super::svd3::{det3, svd3, Mat3};

/// What the fit needs from two matched point sets src_k, dst_k (k = 1..n).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    pub mean_src: [f64; 3],
    pub mean_dst: [f64; 3],
    /// `cross[a][b]` = (1/n) Σ_k (dst_k − μ_dst)_a (src_k − μ_src)_b.
    pub cross: Mat3,
    /// (1/n) Σ_k |src_k − μ_src|².
    pub var_src: f64,
}

impl Moments {
    /// The moments of matched points, computed in two passes (centroid, then
    /// centred sums) in f64.
    pub fn of_points(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Moments {
        assert_eq!(src.len(), dst.len(), "matched point sets");
        let n = src.len().max(1) as f64;
        let mean = |pts: &[[f64; 3]]| {
            let mut m = [0.0; 3];
            for p in pts {
                for a in 0..3 {
                    m[a] += p[a];
                }
            }
            m.map(|x| x / n)
        };
        let (mean_src, mean_dst) = (mean(src), mean(dst));
        let mut cross = [[0.0; 3]; 3];
        let mut var_src = 0.0;
        for (s, d) in src.iter().zip(dst) {
            let s = [0, 1, 2].map(|a| s[a] - mean_src[a]);
            let d = [0, 1, 2].map(|a| d[a] - mean_dst[a]);
            for a in 0..3 {
                var_src += s[a] * s[a];
                for b in 0..3 {
                    cross[a][b] += d[a] * s[b];
                }
            }
        }
        Moments {
            mean_src,
            mean_dst,
            cross: cross.map(|row| row.map(|x| x / n)),
            var_src: var_src / n,
        }
    }
}

/// dst ≈ scale · rotation · src + translation; `rotation` is proper (det +1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: Mat3,
    pub translation: [f64; 3],
}

impl Similarity {
    pub fn identity() -> Similarity {
        Similarity {
            scale: 1.0,
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0; 3],
        }
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [0, 1, 2].map(|a| {
            self.scale * (r[a][0] * p[0] + r[a][1] * p[1] + r[a][2] * p[2]) + self.translation[a]
        })
    }

    /// The three rows of [s·R | t] as f32, the layout `kernels/metrics.wgsl`
    /// reads.
    pub fn rows_f32(&self) -> [f32; 12] {
        let mut out = [0.0f32; 12];
        for a in 0..3 {
            for b in 0..3 {
                out[4 * a + b] = (self.scale * self.rotation[a][b]) as f32;
            }
            out[4 * a + 3] = self.translation[a] as f32;
        }
        out
    }
}

/// Umeyama (1991), Eq. 38–42: with cross = U D Vᵀ, S = diag(1, 1, ±1) so
/// that det(U S Vᵀ) = +1, R = U S Vᵀ, scale = tr(D S) / var_src and
/// t = μ_dst − scale · R μ_src. When the source has no spread (all points
/// equal) the scale is 0: everything maps to the target centroid.
pub fn umeyama(m: &Moments) -> Similarity {
    if m.var_src.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return Similarity {
            scale: 0.0,
            rotation: Similarity::identity().rotation,
            translation: m.mean_dst,
        };
    }
    let svd = svd3(&m.cross);
    let flip = if det3(&svd.u) * det3(&svd.v) < 0.0 {
        -1.0
    } else {
        1.0
    };
    let s = [1.0, 1.0, flip];
    let mut rotation = [[0.0; 3]; 3];
    for (a, row) in rotation.iter_mut().enumerate() {
        for (b, x) in row.iter_mut().enumerate() {
            *x = (0..3).map(|k| svd.u[a][k] * s[k] * svd.v[b][k]).sum();
        }
    }
    let trace: f64 = (0..3).map(|k| svd.sigma[k] * s[k]).sum();
    let scale = trace / m.var_src;
    let translation = [0, 1, 2].map(|a| {
        let r = &rotation[a];
        m.mean_dst[a] - scale * (r[0] * m.mean_src[0] + r[1] * m.mean_src[1] + r[2] * m.mean_src[2])
    });
    Similarity {
        scale,
        rotation,
        translation,
    }
}

/// The least-squares similarity taking `src` onto `dst`.
pub fn fit_similarity(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Similarity {
    umeyama(&Moments::of_points(src, dst))
}
