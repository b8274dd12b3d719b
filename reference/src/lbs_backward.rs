//! Backward of MANO linear blend skinning (`lbs.rs`), by plain reverse-mode
//! differentiation of the forward's formulas in f64, plus an f64 forward that
//! keeps every intermediate (for the backward and for finite differences).
//!
//! Forward, per batch item (SPEC §3):
//!   v_shaped = v_template + shapedirs·β;  J = J_regressor·v_shaped
//!   R_j = Rodrigues(θ_j);  feature = (R_j − I), j ≥ 1, row-major
//!   v_posed = v_shaped + posedirs·feature
//!   G_0 = [R_0 | J_0], G_j = G_parent·[R_j | J_j − J_parent]
//!   A_j = G_j − [0 | G_j·(J_j, 0)]
//!   v = Σ_j w_vj A_j [v_posed; 1] + trans;  joints = G_j[:3, 3] + trans
//! The backward walks these lines bottom-up. The rest joints' dependence on
//! β goes through J_regressor and v_shaped literally (no premultiplied
//! J_regressor·shapedirs), so it is independent of the device's shortcut.
//! Sizes are generic, as in `lbs.rs`.

// The matrix formulas read best with the indices written out.
#![allow(clippy::needless_range_loop)]

use crate::lbs::{Model, OPENPOSE_ORDER};

type Mat3 = [[f64; 3]; 3];
type Mat4 = [[f64; 4]; 4];

/// The ε smplx adds to each component before taking the angle.
const EPS: f64 = 1e-8;

/// Every intermediate of the forward of one batch item.
struct Forward {
    /// Rest joints J_regressor·v_shaped.
    joints: Vec<[f64; 3]>,
    rots: Vec<Mat3>,
    v_posed: Vec<[f64; 3]>,
    /// Global transforms G_j.
    g: Vec<Mat4>,
    a: Vec<Mat4>,
}

fn sizes(m: &Model) -> (usize, usize, usize, usize) {
    let nj = m.parents.len();
    (m.v_template.len() / 3, nj, m.num_betas, 9 * (nj - 1))
}

fn cross_matrix(k: [f64; 3]) -> Mat3 {
    [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]]
}

fn mul3(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn transpose3(a: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = a[j][i];
        }
    }
    out
}

/// Frobenius inner product.
fn inner3(a: &Mat3, b: &Mat3) -> f64 {
    (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| a[i][j] * b[i][j])
        .sum()
}

/// The intermediates of smplx's batch_rodrigues.
struct RodriguesParts {
    angle: f64,
    k: [f64; 3],
    kx: Mat3,
    kx2: Mat3,
}

fn rodrigues_parts(r: [f64; 3]) -> RodriguesParts {
    let angle = ((r[0] + EPS).powi(2) + (r[1] + EPS).powi(2) + (r[2] + EPS).powi(2)).sqrt();
    let k = [r[0] / angle, r[1] / angle, r[2] / angle];
    let kx = cross_matrix(k);
    RodriguesParts {
        angle,
        k,
        kx,
        kx2: mul3(&kx, &kx),
    }
}

/// R = I + sin(angle) K + (1 − cos(angle)) K².
fn rodrigues(r: [f64; 3]) -> Mat3 {
    let p = rodrigues_parts(r);
    let (s, c1) = (p.angle.sin(), 1.0 - p.angle.cos());
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let id = if i == j { 1.0 } else { 0.0 };
            out[i][j] = id + s * p.kx[i][j] + c1 * p.kx2[i][j];
        }
    }
    out
}

/// d r from d R, through R = I + s K + c1 K K, K = [k]×, k = r / angle,
/// s = sin(angle), c1 = 1 − cos(angle), angle = |r + ε|.
pub fn rodrigues_backward(r: [f64; 3], dr_mat: &[[f64; 3]; 3]) -> [f64; 3] {
    let p = rodrigues_parts(r);
    let (s, c1) = (p.angle.sin(), 1.0 - p.angle.cos());
    let ds = inner3(dr_mat, &p.kx);
    let dc1 = inner3(dr_mat, &p.kx2);
    // d(K K) = c1 dR  →  dK += c1 (dR Kᵀ + Kᵀ dR); and dK += s dR.
    let kt = transpose3(&p.kx);
    let left = mul3(dr_mat, &kt);
    let right = mul3(&kt, dr_mat);
    let mut dk_mat = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            dk_mat[i][j] = s * dr_mat[i][j] + c1 * (left[i][j] + right[i][j]);
        }
    }
    // K = [[0, −kz, ky], [kz, 0, −kx], [−ky, kx, 0]].
    let dk = [
        dk_mat[2][1] - dk_mat[1][2],
        dk_mat[0][2] - dk_mat[2][0],
        dk_mat[1][0] - dk_mat[0][1],
    ];
    let mut dangle = ds * p.angle.cos() + dc1 * p.angle.sin();
    let mut dr = [0.0; 3];
    for i in 0..3 {
        // k_i = r_i / angle
        dr[i] += dk[i] / p.angle;
        dangle -= dk[i] * p.k[i] / p.angle;
    }
    for i in 0..3 {
        dr[i] += dangle * (r[i] + EPS) / p.angle;
    }
    dr
}

fn rigid(r: &Mat3, t: [f64; 3]) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        m[i][..3].copy_from_slice(&r[i]);
        m[i][3] = t[i];
    }
    m[3][3] = 1.0;
    m
}

fn mul4(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// The forward of batch item with pose θ [3 J] and β [S], without trans.
fn forward_item(m: &Model, theta: &[f64], beta: &[f64]) -> Forward {
    let (nv, nj, ns, nf) = sizes(m);
    let v_shaped: Vec<[f64; 3]> = (0..nv)
        .map(|v| {
            let mut x = [0.0; 3];
            for (c, xc) in x.iter_mut().enumerate() {
                *xc = m.v_template[v * 3 + c] as f64
                    + (0..ns)
                        .map(|l| m.shapedirs[(v * 3 + c) * ns + l] as f64 * beta[l])
                        .sum::<f64>();
            }
            x
        })
        .collect();
    let joints: Vec<[f64; 3]> = (0..nj)
        .map(|j| {
            let mut x = [0.0; 3];
            for (v, vs) in v_shaped.iter().enumerate() {
                for c in 0..3 {
                    x[c] += m.j_regressor[j * nv + v] as f64 * vs[c];
                }
            }
            x
        })
        .collect();
    let rots: Vec<Mat3> = (0..nj)
        .map(|j| rodrigues([theta[3 * j], theta[3 * j + 1], theta[3 * j + 2]]))
        .collect();
    let mut feature = Vec::with_capacity(nf);
    for r in &rots[1..] {
        for i in 0..3 {
            for k in 0..3 {
                feature.push(r[i][k] - if i == k { 1.0 } else { 0.0 });
            }
        }
    }
    let v_posed: Vec<[f64; 3]> = (0..nv)
        .map(|v| {
            let mut x = v_shaped[v];
            for (c, xc) in x.iter_mut().enumerate() {
                for (f, &fv) in feature.iter().enumerate() {
                    *xc += m.posedirs[(v * 3 + c) * nf + f] as f64 * fv;
                }
            }
            x
        })
        .collect();
    let mut g: Vec<Mat4> = Vec::with_capacity(nj);
    for j in 0..nj {
        let gj = match m.parents[j] {
            p if p < 0 => rigid(&rots[j], joints[j]),
            p => {
                let p = p as usize;
                let t = [0, 1, 2].map(|c| joints[j][c] - joints[p][c]);
                mul4(&g[p], &rigid(&rots[j], t))
            }
        };
        g.push(gj);
    }
    let a = g
        .iter()
        .zip(&joints)
        .map(|(gj, jj)| {
            let mut aj = *gj;
            for (i, row) in aj.iter_mut().enumerate() {
                row[3] -= (0..3).map(|k| gj[i][k] * jj[k]).sum::<f64>();
            }
            aj
        })
        .collect();
    Forward {
        joints,
        rots,
        v_posed,
        g,
        a,
    }
}

/// The forward in f64 on f64 inputs (for finite differences): vertices
/// [B, V, 3] and posed joints [B, J, 3], both shifted by trans.
pub fn lbs_f64(
    m: &Model,
    pose: &[f64],
    betas: &[f64],
    trans: &[f64],
    batch: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (nv, nj, ns, _) = sizes(m);
    let mut verts = Vec::with_capacity(batch * nv * 3);
    let mut joints = Vec::with_capacity(batch * nj * 3);
    for b in 0..batch {
        let f = forward_item(
            m,
            &pose[b * 3 * nj..(b + 1) * 3 * nj],
            &betas[b * ns..(b + 1) * ns],
        );
        let tr = &trans[b * 3..b * 3 + 3];
        for (v, vp) in f.v_posed.iter().enumerate() {
            let h = [vp[0], vp[1], vp[2], 1.0];
            for (c, &t) in tr.iter().enumerate() {
                let x: f64 = (0..nj)
                    .map(|j| {
                        m.weights[v * nj + j] as f64
                            * (0..4).map(|k| f.a[j][c][k] * h[k]).sum::<f64>()
                    })
                    .sum();
                verts.push(x + t);
            }
        }
        for gj in &f.g {
            for (c, &t) in tr.iter().enumerate() {
                joints.push(gj[c][3] + t);
            }
        }
    }
    (verts, joints)
}

/// Gradients of a loss w.r.t. the MANO inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct LbsGrads<T> {
    /// [B, 3 J]
    pub pose: Vec<T>,
    /// [B, S]
    pub betas: Vec<T>,
    /// [B, 3]
    pub trans: Vec<T>,
}

/// Backward in f64 on f64 inputs: given d vertices [B, V, 3] and d joints
/// [B, J, 3] (None = zero), the gradients w.r.t. pose, betas and trans.
pub fn lbs_backward_f64(
    m: &Model,
    pose: &[f64],
    betas: &[f64],
    batch: usize,
    d_verts: Option<&[f64]>,
    d_joints: Option<&[f64]>,
) -> LbsGrads<f64> {
    let (nv, nj, ns, nf) = sizes(m);
    let mut grads = LbsGrads {
        pose: vec![0.0; batch * 3 * nj],
        betas: vec![0.0; batch * ns],
        trans: vec![0.0; batch * 3],
    };
    for b in 0..batch {
        let theta = &pose[b * 3 * nj..(b + 1) * 3 * nj];
        let f = forward_item(m, theta, &betas[b * ns..(b + 1) * ns]);
        let dv = |v: usize, c: usize| d_verts.map_or(0.0, |d| d[(b * nv + v) * 3 + c]);
        let djo = |j: usize, c: usize| d_joints.map_or(0.0, |d| d[(b * nj + j) * 3 + c]);

        // v = Σ_j w_vj A_j h_v + trans, h_v = [v_posed; 1].
        let mut d_a = vec![[[0.0f64; 4]; 4]; nj];
        let mut d_vposed = vec![[0.0f64; 3]; nv];
        for v in 0..nv {
            let h = [f.v_posed[v][0], f.v_posed[v][1], f.v_posed[v][2], 1.0];
            for c in 0..3 {
                let g = dv(v, c);
                grads.trans[b * 3 + c] += g;
                for j in 0..nj {
                    let w = m.weights[v * nj + j] as f64;
                    for k in 0..4 {
                        d_a[j][c][k] += w * g * h[k];
                    }
                    for k in 0..3 {
                        d_vposed[v][k] += w * g * f.a[j][c][k];
                    }
                }
            }
        }
        // v_posed = v_shaped + posedirs·feature.
        let mut d_feature = vec![0.0f64; nf];
        for (v, dvp) in d_vposed.iter().enumerate() {
            for (c, &g) in dvp.iter().enumerate() {
                for (k, df) in d_feature.iter_mut().enumerate() {
                    *df += m.posedirs[(v * 3 + c) * nf + k] as f64 * g;
                }
            }
        }
        let mut d_vshaped = d_vposed;
        // A_j = G_j − [0 | G_j·(J_j, 0)]: the rotation part of G_j and J_j
        // both feed the last column.
        let mut d_g = vec![[[0.0f64; 4]; 4]; nj];
        let mut d_rest = vec![[0.0f64; 3]; nj];
        for j in 0..nj {
            for i in 0..3 {
                for k in 0..3 {
                    d_g[j][i][k] += d_a[j][i][k] - d_a[j][i][3] * f.joints[j][k];
                    d_rest[j][k] -= d_a[j][i][3] * f.g[j][i][k];
                }
                d_g[j][i][3] += d_a[j][i][3] + djo(j, i);
                grads.trans[b * 3 + i] += djo(j, i);
            }
        }
        // Kinematic chain, children before parents.
        let mut d_rot = vec![[[0.0f64; 3]; 3]; nj];
        for j in (0..nj).rev() {
            let p = m.parents[j];
            if p < 0 {
                for i in 0..3 {
                    d_rot[j][i].copy_from_slice(&d_g[j][i][..3]);
                    d_rest[j][i] += d_g[j][i][3];
                }
                continue;
            }
            let p = p as usize;
            let t = [0, 1, 2].map(|c| f.joints[j][c] - f.joints[p][c]);
            let local = rigid(&f.rots[j], t);
            // G_j = G_p L_j: dG_p += dG_j L_jᵀ, dL_j = G_pᵀ dG_j.
            for i in 0..4 {
                for k in 0..4 {
                    let from_child: f64 = (0..4).map(|n| d_g[j][i][n] * local[k][n]).sum();
                    d_g[p][i][k] += from_child;
                }
            }
            let mut d_local = [[0.0f64; 4]; 4];
            for (i, row) in d_local.iter_mut().enumerate() {
                for (k, x) in row.iter_mut().enumerate() {
                    *x = (0..4).map(|n| f.g[p][n][i] * d_g[j][n][k]).sum();
                }
            }
            for i in 0..3 {
                d_rot[j][i].copy_from_slice(&d_local[i][..3]);
                d_rest[j][i] += d_local[i][3];
                d_rest[p][i] -= d_local[i][3];
            }
        }
        for j in 1..nj {
            for i in 0..3 {
                for k in 0..3 {
                    d_rot[j][i][k] += d_feature[(j - 1) * 9 + i * 3 + k];
                }
            }
        }
        for j in 0..nj {
            let r = [theta[3 * j], theta[3 * j + 1], theta[3 * j + 2]];
            let dr = rodrigues_backward(r, &d_rot[j]);
            grads.pose[b * 3 * nj + 3 * j..b * 3 * nj + 3 * j + 3].copy_from_slice(&dr);
        }
        // J = J_regressor·v_shaped.
        for (v, dvs) in d_vshaped.iter_mut().enumerate() {
            for (j, dr) in d_rest.iter().enumerate() {
                let w = m.j_regressor[j * nv + v] as f64;
                for c in 0..3 {
                    dvs[c] += w * dr[c];
                }
            }
        }
        // v_shaped = v_template + shapedirs·β.
        for (v, dvs) in d_vshaped.iter().enumerate() {
            for (c, &g) in dvs.iter().enumerate() {
                for l in 0..ns {
                    grads.betas[b * ns + l] += m.shapedirs[(v * 3 + c) * ns + l] as f64 * g;
                }
            }
        }
    }
    grads
}

/// `lbs_backward_f64` on f32 inputs and gradients (computed in f64).
pub fn lbs_backward(
    m: &Model,
    pose: &[f32],
    betas: &[f32],
    batch: usize,
    d_verts: Option<&[f32]>,
    d_joints: Option<&[f32]>,
) -> LbsGrads<f32> {
    let wide = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<f64>>();
    let (dv, dj) = (d_verts.map(wide), d_joints.map(wide));
    let g = lbs_backward_f64(
        m,
        &wide(pose),
        &wide(betas),
        batch,
        dv.as_deref(),
        dj.as_deref(),
    );
    let narrow = |x: Vec<f64>| x.into_iter().map(|v| v as f32).collect();
    LbsGrads {
        pose: narrow(g.pose),
        betas: narrow(g.betas),
        trans: narrow(g.trans),
    }
}

/// Backward of `lbs::keypoints21`: (d vertices [B, V, 3], d joints [B, 16, 3])
/// from d keypoints [B, 21, 3]; each keypoint's gradient goes back to the
/// row it was copied from (summed where two keypoints share one).
pub fn keypoints21_backward(
    d_kp: &[f32],
    batch: usize,
    num_verts: usize,
    fingertips: &[usize; 5],
) -> (Vec<f32>, Vec<f32>) {
    let mut dv = vec![0.0f64; batch * num_verts * 3];
    let mut dj = vec![0.0f64; batch * 16 * 3];
    for b in 0..batch {
        for (i, &k) in OPENPOSE_ORDER.iter().enumerate() {
            for c in 0..3 {
                let g = d_kp[(b * 21 + i) * 3 + c] as f64;
                if k < 16 {
                    dj[(b * 16 + k) * 3 + c] += g;
                } else {
                    dv[(b * num_verts + fingertips[k - 16]) * 3 + c] += g;
                }
            }
        }
    }
    let narrow = |x: Vec<f64>| x.into_iter().map(|v| v as f32).collect();
    (narrow(dv), narrow(dj))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One joint, pose about z by angle a: R = [[cos, −sin, 0], [sin, cos, 0], [0, 0, 1]],
    /// so with dR = [[0, −1, 0], [1, 0, 0], [0, 0, 0]] the loss is 2 sin(a)
    /// and its derivative w.r.t. r_z is 2 cos(a).
    #[test]
    fn rodrigues_backward_about_z_by_hand() {
        let dr_mat = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        for a in [0.3f64, 1.0, 2.5] {
            let dr = rodrigues_backward([0.0, 0.0, a], &dr_mat);
            assert!((dr[2] - 2.0 * a.cos()).abs() < 1e-7, "{dr:?} at {a}");
            // Tilting the axis changes R only at second order in this loss.
            assert!(dr[0].abs() < 1e-6 && dr[1].abs() < 1e-6, "{dr:?} at {a}");
        }
    }

    /// At θ = 0, R ≈ I + [θ]×: dR/dθ_x is the generator of x rotations.
    #[test]
    fn rodrigues_backward_at_zero_is_the_generator() {
        let mut dr_mat = [[0.0; 3]; 3];
        dr_mat[2][1] = 1.0; // picks R[2][1] ≈ θ_x
        let dr = rodrigues_backward([0.0; 3], &dr_mat);
        assert!((dr[0] - 1.0).abs() < 1e-7 && dr[1].abs() < 1e-7 && dr[2].abs() < 1e-7);
    }

    /// Two joints, the child at (1, 0, 0) holding both vertices: a vertex
    /// at (2, 0, 0) swings about the child's z axis with radius 1, so
    /// d v_y / d θ_1z = 1 at rest, and d v / d trans = I.
    #[test]
    fn two_joint_chain_by_hand() {
        let v_template = [2.0, 0.0, 0.0, 1.0, 0.0, 1.0];
        let shapedirs = [0.0; 6];
        let posedirs = [0.0; 2 * 3 * 9];
        let j_regressor = [0.0, 0.0, 0.5, 0.0];
        let weights = [0.0, 1.0, 0.0, 1.0];
        let m = Model {
            v_template: &v_template,
            shapedirs: &shapedirs,
            posedirs: &posedirs,
            j_regressor: &j_regressor,
            weights: &weights,
            parents: &[-1, 0],
            num_betas: 1,
        };
        let mut d_verts = [0.0; 6];
        d_verts[1] = 1.0; // vertex 0, y
        let g = lbs_backward(&m, &[0.0; 6], &[0.0], 1, Some(&d_verts), None);
        assert!((g.pose[5] - 1.0).abs() < 1e-7, "{:?}", g.pose);
        // The root's z rotation swings it about the origin with radius 2.
        assert!((g.pose[2] - 2.0).abs() < 1e-7, "{:?}", g.pose);
        assert_eq!(g.trans, vec![0.0, 1.0, 0.0]);
    }

    #[test]
    fn keypoint_gradients_go_back_to_their_sources() {
        let d_kp: Vec<f32> = (0..63).map(|i| i as f32).collect();
        let (dv, dj) = keypoints21_backward(&d_kp, 1, 10, &[5, 1, 2, 3, 4]);
        // Keypoint 1 is joint 13, keypoint 4 the thumb tip (vertex 5).
        assert_eq!(&dj[13 * 3..13 * 3 + 3], &[3.0, 4.0, 5.0]);
        assert_eq!(&dv[5 * 3..5 * 3 + 3], &[12.0, 13.0, 14.0]);
        assert_eq!(dv[0], 0.0);
    }
}
