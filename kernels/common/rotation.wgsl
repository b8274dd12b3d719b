// Axis-angle rotations (Rodrigues, as smplx) and their backward, for the MANO
// kinematic chain. One formulation serves the forward and the backward:
//   R = I + sin(a) K + (1 − cos a) K²,  a = |r + ε|,  K = [r / a]×,
// with 1 − cos a computed as 2 sin²(a/2), the same value without the
// cancellation at small angles. Matrices are WGSL mat3x3 (column-major):
// m[c][r] is row r, column c.

const RODRIGUES_EPS: f32 = 1e-8;

// [k]×, so that cross_matrix(k) * v = k × v.
fn cross_matrix(k: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(0.0, k.z, -k.y), vec3<f32>(-k.z, 0.0, k.x), vec3<f32>(k.y, -k.x, 0.0));
}

fn rodrigues(r: vec3<f32>) -> mat3x3<f32> {
    let angle = length(r + vec3<f32>(RODRIGUES_EPS));
    let kx = cross_matrix(r / angle);
    let h = sin(0.5 * angle);
    let identity = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    return identity + kx * sin(angle) + (kx * kx) * (2.0 * h * h);
}

fn frobenius(a: mat3x3<f32>, b: mat3x3<f32>) -> f32 {
    return dot(a[0], b[0]) + dot(a[1], b[1]) + dot(a[2], b[2]);
}

// a bᵀ
fn outer(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

// d r from d R through `rodrigues`: R = I + s K + c1 K K with s = sin a,
// c1 = 1 − cos a, K = [k]×, k = r / a, a = |r + ε|.
fn rodrigues_backward(r: vec3<f32>, d_r: mat3x3<f32>) -> vec3<f32> {
    let angle = length(r + vec3<f32>(RODRIGUES_EPS));
    let k = r / angle;
    let kx = cross_matrix(k);
    let s = sin(angle);
    let h = sin(0.5 * angle);
    let c1 = 2.0 * h * h;
    let ds = frobenius(d_r, kx);
    let dc1 = frobenius(d_r, kx * kx);
    let kt = transpose(kx);
    let dk_mat = d_r * s + (d_r * kt + kt * d_r) * c1;
    // K's entries: row 2 col 1 is kx, row 0 col 2 is ky, row 1 col 0 is kz,
    // and their mirrors carry minus signs.
    let dk = vec3<f32>(dk_mat[1].z - dk_mat[2].y, dk_mat[2].x - dk_mat[0].z, dk_mat[0].y - dk_mat[1].x);
    let dangle = ds * cos(angle) + dc1 * s - dot(dk, k) / angle;
    return dk / angle + (r + vec3<f32>(RODRIGUES_EPS)) * (dangle / angle);
}
