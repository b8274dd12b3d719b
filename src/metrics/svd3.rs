//! Singular value decomposition of a 3×3 matrix by one-sided Jacobi
//! (Hestenes) rotations, in f64.
//!
//! The columns of W = A·V are orthogonalised pairwise by plane rotations that
//! are also applied to V (starting from I) until every pair is orthogonal to
//! working precision; then σ_k = |w_k| and u_k = w_k / σ_k. It converges for
//! any matrix (rank-deficient, repeated or zero singular values) and keeps V
//! orthogonal to rounding. Columns of U whose singular value is negligible
//! are completed to an orthonormal basis instead of being normalised noise.

pub type Mat3 = [[f64; 3]; 3];

/// A = U · diag(sigma) · Vᵀ with sigma descending and non-negative, and U, V
/// orthogonal (either may have determinant −1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Svd3 {
    pub u: Mat3,
    pub sigma: [f64; 3],
    pub v: Mat3,
}

/// Below this relative size a singular value counts as zero when building U.
const NEGLIGIBLE: f64 = 1e-12;
/// A column pair is orthogonal when |w_i·w_j| ≤ ORTHOGONAL · |w_i| |w_j|.
const ORTHOGONAL: f64 = 1e-15;
/// One-sided Jacobi on 3×3 converges quadratically; 5–6 sweeps is typical.
const MAX_SWEEPS: usize = 64;

pub fn svd3(a: &Mat3) -> Svd3 {
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    // Scale to unit max entry so that squared column norms neither overflow
    // nor underflow (covariances of joints in metres are ~1e-3).
    let max = a.iter().flatten().fold(0.0f64, |m, &x| m.max(x.abs()));
    if max == 0.0 || !max.is_finite() {
        return Svd3 {
            u: identity,
            sigma: [if max.is_finite() { 0.0 } else { f64::NAN }; 3],
            v: identity,
        };
    }
    let mut w = a.map(|row| row.map(|x| x / max));
    let mut v = identity;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
            for row in &w {
                alpha += row[i] * row[i];
                beta += row[j] * row[j];
                gamma += row[i] * row[j];
            }
            if gamma.abs() <= ORTHOGONAL * (alpha * beta).sqrt() {
                continue;
            }
            rotated = true;
            // The rotation angle that zeroes w_i·w_j: tan φ = t, the smaller
            // root of t² + 2ζt − 1 = 0.
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
            let c = 1.0 / (1.0 + t * t).sqrt();
            let s = c * t;
            for m in [&mut w, &mut v] {
                for row in m.iter_mut() {
                    let (x, y) = (row[i], row[j]);
                    row[i] = c * x - s * y;
                    row[j] = s * x + c * y;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let norms = [0, 1, 2].map(|k| column_norm(&w, k));
    let mut order = [0, 1, 2];
    order.sort_by(|&x, &y| norms[y].total_cmp(&norms[x]));
    let sigma = order.map(|k| norms[k] * max);
    let column = |m: &Mat3, k: usize| [m[0][k], m[1][k], m[2][k]];
    let vs = order.map(|k| column(&v, k));
    let ws = order.map(|k| column(&w, k));
    let scaled = order.map(|k| norms[k]);
    let tiny = scaled[0] * NEGLIGIBLE;

    let u0 = scale(ws[0], 1.0 / scaled[0]);
    let u1 = if scaled[1] > tiny {
        normalise(sub(
            scale(ws[1], 1.0 / scaled[1]),
            scale(u0, dot(u0, ws[1]) / scaled[1]),
        ))
    } else {
        any_orthogonal(u0)
    };
    let u2 = if scaled[2] > tiny {
        let x = scale(ws[2], 1.0 / scaled[2]);
        normalise(sub(sub(x, scale(u0, dot(u0, x))), scale(u1, dot(u1, x))))
    } else {
        cross(u0, u1)
    };
    Svd3 {
        u: from_columns([u0, u1, u2]),
        sigma,
        v: from_columns(vs),
    }
}

pub fn det3(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn column_norm(m: &Mat3, k: usize) -> f64 {
    (m[0][k] * m[0][k] + m[1][k] * m[1][k] + m[2][k] * m[2][k]).sqrt()
}

fn from_columns(c: [[f64; 3]; 3]) -> Mat3 {
    [
        [c[0][0], c[1][0], c[2][0]],
        [c[0][1], c[1][1], c[2][1]],
        [c[0][2], c[1][2], c[2][2]],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|x| x * s)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalise(a: [f64; 3]) -> [f64; 3] {
    scale(a, 1.0 / dot(a, a).sqrt())
}

/// A unit vector orthogonal to the unit vector `a`: the axis least aligned
/// with `a`, with its `a` component removed.
fn any_orthogonal(a: [f64; 3]) -> [f64; 3] {
    let k = (0..3)
        .min_by(|&x, &y| a[x].abs().total_cmp(&a[y].abs()))
        .unwrap();
    let mut e = [0.0; 3];
    e[k] = 1.0;
    normalise(sub(e, scale(a, a[k])))
}
