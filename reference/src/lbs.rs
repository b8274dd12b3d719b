//! MANO linear blend skinning on the CPU, following SPEC §3 (manopth/smplx)
//! literally, in f64: v_shaped = v_template + shapedirs·β; J = J_regressor·
//! v_shaped; R_j = Rodrigues(θ_j); pose feature = (R_j − I) of the non-root
//! joints, row-major; v_posed = v_shaped + posedirs·feature; G_0 = [R_0|J_0],
//! G_j = G_parent·[R_j | J_j − J_parent]; A_j = G_j − [0 | G_j·(J_j, 0)];
//! v = Σ_j w_vj A_j [v_posed; 1] + trans; posed joints = G[:, :3, 3] + trans.
//!
//! Sizes are generic (vertex, joint and beta counts come from the arrays) so
//! that the unit tests can use tiny hand-checked models.

type Mat4 = [[f64; 4]; 4];

/// Model arrays, row-major, MANO's own layouts.
pub struct Model<'a> {
    /// [V, 3]
    pub v_template: &'a [f32],
    /// [V, 3, S]
    pub shapedirs: &'a [f32],
    /// [V, 3, 9 (J − 1)]
    pub posedirs: &'a [f32],
    /// [J, V]
    pub j_regressor: &'a [f32],
    /// [V, J]
    pub weights: &'a [f32],
    /// [J], the root's parent is −1; parents come before their children.
    pub parents: &'a [i64],
    /// S, the number of shape coefficients.
    pub num_betas: usize,
}

/// Axis-angle to rotation matrix as smplx's batch_rodrigues: angle = |r + ε|
/// (ε = 1e-8 added to each component), k = r / angle,
/// R = I + sin(angle) K + (1 − cos(angle)) K², K the cross-product matrix of k.
pub fn rodrigues(r: [f64; 3]) -> [[f64; 3]; 3] {
    let eps = 1e-8;
    let angle = ((r[0] + eps).powi(2) + (r[1] + eps).powi(2) + (r[2] + eps).powi(2)).sqrt();
    let k = [r[0] / angle, r[1] / angle, r[2] / angle];
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let (s, c) = (angle.sin(), angle.cos());
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let kk: f64 = (0..3).map(|m| kx[i][m] * kx[m][j]).sum();
            let id = if i == j { 1.0 } else { 0.0 };
            out[i][j] = id + s * kx[i][j] + (1.0 - c) * kk;
        }
    }
    out
}

fn matmul4(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// [R | t; 0 0 0 1]
fn rigid(r: &[[f64; 3]; 3], t: [f64; 3]) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        m[i][..3].copy_from_slice(&r[i]);
        m[i][3] = t[i];
    }
    m[3][3] = 1.0;
    m
}

/// Skins a batch: `pose` [B, 3 J] axis-angle, `betas` [B, S], `trans` [B, 3].
/// Returns (vertices [B, V, 3], posed joints [B, J, 3]), both shifted by trans.
pub fn lbs(
    m: &Model,
    pose: &[f32],
    betas: &[f32],
    trans: &[f32],
    batch: usize,
) -> (Vec<f32>, Vec<f32>) {
    let nv = m.v_template.len() / 3;
    let nj = m.parents.len();
    let ns = m.num_betas;
    let nf = 9 * (nj - 1);
    let mut verts = Vec::with_capacity(batch * nv * 3);
    let mut joints_out = Vec::with_capacity(batch * nj * 3);
    for b in 0..batch {
        let beta = &betas[b * ns..(b + 1) * ns];
        // v_shaped = v_template + shapedirs·β
        let mut v_shaped = vec![[0.0f64; 3]; nv];
        for (v, vs) in v_shaped.iter_mut().enumerate() {
            for (c, x) in vs.iter_mut().enumerate() {
                *x = m.v_template[v * 3 + c] as f64;
                for (l, &bl) in beta.iter().enumerate() {
                    *x += m.shapedirs[(v * 3 + c) * ns + l] as f64 * bl as f64;
                }
            }
        }
        // J = J_regressor·v_shaped
        let mut joints = vec![[0.0f64; 3]; nj];
        for (j, jj) in joints.iter_mut().enumerate() {
            for (v, vs) in v_shaped.iter().enumerate() {
                let w = m.j_regressor[j * nv + v] as f64;
                for c in 0..3 {
                    jj[c] += w * vs[c];
                }
            }
        }
        // Rotations and the pose feature of the non-root joints.
        let rots: Vec<[[f64; 3]; 3]> = (0..nj)
            .map(|j| {
                let p = &pose[b * 3 * nj + 3 * j..b * 3 * nj + 3 * j + 3];
                rodrigues([p[0] as f64, p[1] as f64, p[2] as f64])
            })
            .collect();
        let mut feature = Vec::with_capacity(nf);
        for r in &rots[1..] {
            for (i, row) in r.iter().enumerate() {
                for (k, &x) in row.iter().enumerate() {
                    feature.push(x - if i == k { 1.0 } else { 0.0 });
                }
            }
        }
        // v_posed = v_shaped + posedirs·feature
        let mut v_posed = v_shaped.clone();
        for (v, vp) in v_posed.iter_mut().enumerate() {
            for (c, x) in vp.iter_mut().enumerate() {
                for (k, &f) in feature.iter().enumerate() {
                    *x += m.posedirs[(v * 3 + c) * nf + k] as f64 * f;
                }
            }
        }
        // Kinematic chain.
        let mut g: Vec<Mat4> = Vec::with_capacity(nj);
        for j in 0..nj {
            let gj = if m.parents[j] < 0 {
                rigid(&rots[j], joints[j])
            } else {
                let p = m.parents[j] as usize;
                let t = [
                    joints[j][0] - joints[p][0],
                    joints[j][1] - joints[p][1],
                    joints[j][2] - joints[p][2],
                ];
                matmul4(&g[p], &rigid(&rots[j], t))
            };
            g.push(gj);
        }
        // A_j = G_j − [0 | G_j·(J_j, 0)]
        let a: Vec<Mat4> = g
            .iter()
            .zip(&joints)
            .map(|(gj, jj)| {
                let mut aj = *gj;
                for (i, row) in aj.iter_mut().enumerate() {
                    let gjj: f64 = (0..3).map(|k| gj[i][k] * jj[k]).sum();
                    row[3] -= gjj;
                }
                aj
            })
            .collect();
        let tr = &trans[b * 3..b * 3 + 3];
        for (v, vp) in v_posed.iter().enumerate() {
            let h = [vp[0], vp[1], vp[2], 1.0];
            for (c, &t) in tr.iter().enumerate() {
                let mut x = 0.0;
                for (j, aj) in a.iter().enumerate() {
                    let w = m.weights[v * nj + j] as f64;
                    x += w * (0..4).map(|k| aj[c][k] * h[k]).sum::<f64>();
                }
                verts.push((x + t as f64) as f32);
            }
        }
        for gj in &g {
            for (c, &t) in tr.iter().enumerate() {
                joints_out.push((gj[c][3] + t as f64) as f32);
            }
        }
    }
    (verts, joints_out)
}

/// OpenPose order of [16 MANO joints, 5 fingertips (thumb, index, middle,
/// ring, pinky)].
pub const OPENPOSE_ORDER: [usize; 21] = [
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
];

/// 21 keypoints [B, 21, 3] from vertices [B, V, 3] and joints [B, 16, 3]:
/// the fingertip vertices are appended to the joints, then reordered.
pub fn keypoints21(
    verts: &[f32],
    joints: &[f32],
    batch: usize,
    num_verts: usize,
    fingertips: &[usize; 5],
) -> Vec<f32> {
    let mut out = Vec::with_capacity(batch * 63);
    for b in 0..batch {
        let mut all: Vec<&[f32]> = (0..16)
            .map(|j| &joints[(b * 16 + j) * 3..(b * 16 + j) * 3 + 3])
            .collect();
        for &v in fingertips {
            all.push(&verts[(b * num_verts + v) * 3..(b * num_verts + v) * 3 + 3]);
        }
        for &k in &OPENPOSE_ORDER {
            out.extend_from_slice(all[k]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-7
    }

    #[test]
    fn rodrigues_quarter_turn_about_z() {
        let r = rodrigues([0.0, 0.0, FRAC_PI_2]);
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        for i in 0..3 {
            for j in 0..3 {
                assert!(close(r[i][j], want[i][j]), "{r:?}");
            }
        }
    }

    #[test]
    fn rodrigues_of_zero_is_identity() {
        let r = rodrigues([0.0; 3]);
        assert_eq!(r, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    }

    /// Two joints (root at the origin, child at (1,0,0)), two vertices
    /// following the child, one shape coefficient that moves vertex 0 in y.
    #[test]
    fn two_joint_chain_by_hand() {
        let v_template = [2.0, 0.0, 0.0, 1.0, 0.0, 1.0];
        let shapedirs = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]; // [2, 3, 1]
        let posedirs = [0.0; 2 * 3 * 9];
        // J_0 = 0, J_1 = the mean of... chosen to be (1, 0, 0) exactly:
        // J_1 = 0.5 v0 + 0.0 v1 with v0 = (2, β, 0); β = 0 below.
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
        // Child turns a quarter about z: vertices rotate about J_1 = (1,0,0).
        let pose = [0.0, 0.0, 0.0, 0.0, 0.0, FRAC_PI_2 as f32];
        let (v, j) = lbs(&m, &pose, &[0.0], &[0.0, 0.0, 10.0], 1);
        let want_v = [1.0, 1.0, 10.0, 1.0, 0.0, 11.0];
        let want_j = [0.0, 0.0, 10.0, 1.0, 0.0, 10.0];
        for (g, w) in v.iter().zip(&want_v) {
            assert!((*g as f64 - w).abs() < 1e-6, "vertices {v:?}");
        }
        for (g, w) in j.iter().zip(&want_j) {
            assert!((*g as f64 - w).abs() < 1e-6, "joints {j:?}");
        }
        // Root turns a quarter about z: everything rotates about the origin,
        // and β = 1 first moves vertex 0 to (2, 1, 0) and J_1 to (1, 0.5, 0).
        let pose = [0.0, 0.0, FRAC_PI_2 as f32, 0.0, 0.0, 0.0];
        let (v, j) = lbs(&m, &pose, &[1.0], &[0.0; 3], 1);
        let want_v = [-1.0, 2.0, 0.0, 0.0, 1.0, 1.0];
        let want_j = [0.0, 0.0, 0.0, -0.5, 1.0, 0.0];
        for (g, w) in v.iter().zip(&want_v) {
            assert!((*g as f64 - w).abs() < 1e-6, "vertices {v:?}");
        }
        for (g, w) in j.iter().zip(&want_j) {
            assert!((*g as f64 - w).abs() < 1e-6, "joints {j:?}");
        }
    }

    #[test]
    fn keypoints_follow_openpose_order() {
        // Joint j holds (j, 0, 0); vertex v holds (100 + v, 0, 0).
        let joints: Vec<f32> = (0..16).flat_map(|j| [j as f32, 0.0, 0.0]).collect();
        let verts: Vec<f32> = (0..10).flat_map(|v| [100.0 + v as f32, 0.0, 0.0]).collect();
        let k = keypoints21(&verts, &joints, 1, 10, &[5, 1, 2, 3, 4]);
        let xs: Vec<f32> = k.chunks(3).map(|p| p[0]).collect();
        // Thumb: joints 13, 14, 15 then the thumb tip (vertex 5).
        assert_eq!(&xs[..5], &[0.0, 13.0, 14.0, 15.0, 105.0]);
        // Index: 1, 2, 3, tip vertex 1; pinky last: 7, 8, 9, tip vertex 4.
        assert_eq!(&xs[5..9], &[1.0, 2.0, 3.0, 101.0]);
        assert_eq!(&xs[17..], &[7.0, 8.0, 9.0, 104.0]);
    }
}
