// MANO linear blend skinning (SPEC §3, as manopth/smplx), in two stages,
// plus the 21-keypoint gather.
//
// v1 `chain`: one invocation per batch item. Rest joints come from betas
// directly, J = J_template + J_shapedirs·β, with J_template = J_regressor·
// v_template and J_shapedirs = J_regressor·shapedirs premultiplied at model
// load (the regressor is linear, so this equals J_regressor·v_shaped without
// touching 778 vertices). Then Rodrigues per joint (ε = 1e-8 as smplx), the
// kinematic chain over the 16 joints (parents in the uniform, parents before
// children), and out: A_j = G_j − [0 | G_j·J_j] as 3 row vec4s, the 135 pose
// features (R_j − I of joints 1..15, row-major, padded to 136), and the posed
// joints G_j[:3, 3] + trans. 1 − cos is computed as 2 sin²(θ/2), the same
// value without the cancellation at small angles.
// v1 `skin`: one invocation per (batch item, vertex), vertex fastest so that
// a workgroup shares one batch item's A and features (uniform loads) and
// reads neighbouring vertices' blend shapes (coalesced). Blend shapes are
// stored by the launcher as [component][vertex] vec4 (xyz, w = 0): row 0 is
// v_template, rows 1..10 the shape directions, and the pose directions are
// a separate [136][vertex] array (row 135 zero), so each term is one 16-byte
// load. v = Σ_j w_vj A_j [v_posed; 1] + trans.
// v1 `keypoints21`: one invocation per (batch item, keypoint): source k < 16
// is joint k, else vertex k − 16 (the launcher builds the OpenPose table).

const NJ: u32 = 16u;
const NB: u32 = 10u;
// Pose features padded to a multiple of 4 (135 + 1 zero).
const NF4: u32 = 34u;

// ---- chain ----------------------------------------------------------------

struct ChainParams {
    batch: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    // Parent of each joint (joint 0's entry is unused).
    parents: array<vec4<u32>, 4>,
}

@group(0) @binding(0) var<uniform> cp: ChainParams;
@group(0) @binding(1) var<storage, read> c_pose: array<f32>;
@group(0) @binding(2) var<storage, read> c_betas: array<f32>;
@group(0) @binding(3) var<storage, read> c_trans: array<f32>;
// [1 + NB][NJ] vec4: J_template then J_shapedirs per beta.
@group(0) @binding(4) var<storage, read> c_jblend: array<vec4<f32>>;
// [B][NJ][3] rows of A.
@group(0) @binding(5) var<storage, read_write> c_a: array<vec4<f32>>;
// [B][136] pose features.
@group(0) @binding(6) var<storage, read_write> c_feat: array<f32>;
// [B][NJ][3] posed joints + trans.
@group(0) @binding(7) var<storage, read_write> c_joints: array<f32>;

// Rows of the rotation matrix of axis-angle r.
fn rodrigues(r: vec3<f32>) -> array<vec3<f32>, 3> {
    let angle = length(r + vec3<f32>(1e-8));
    let k = r / angle;
    let s = sin(angle);
    let h = sin(0.5 * angle);
    let c1 = 2.0 * h * h; // 1 - cos(angle)
    // R = I + s K + c1 K², with K² = k kᵀ − (k·k) I.
    let kk = dot(k, k);
    return array<vec3<f32>, 3>(
        vec3<f32>(1.0 + c1 * (k.x * k.x - kk), -s * k.z + c1 * k.x * k.y, s * k.y + c1 * k.x * k.z),
        vec3<f32>(s * k.z + c1 * k.y * k.x, 1.0 + c1 * (k.y * k.y - kk), -s * k.x + c1 * k.y * k.z),
        vec3<f32>(-s * k.y + c1 * k.z * k.x, s * k.x + c1 * k.z * k.y, 1.0 + c1 * (k.z * k.z - kk)),
    );
}

@compute @workgroup_size(64)
fn chain(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if b >= cp.batch {
        return;
    }
    var rest: array<vec3<f32>, 16>;
    for (var j = 0u; j < NJ; j++) {
        rest[j] = c_jblend[j].xyz;
    }
    for (var l = 0u; l < NB; l++) {
        let beta = c_betas[b * NB + l];
        for (var j = 0u; j < NJ; j++) {
            rest[j] += c_jblend[(1u + l) * NJ + j].xyz * beta;
        }
    }
    let tr = vec3<f32>(c_trans[b * 3u], c_trans[b * 3u + 1u], c_trans[b * 3u + 2u]);
    // Rows of the global transforms G_j (rotation | translation).
    var g0: array<vec4<f32>, 16>;
    var g1: array<vec4<f32>, 16>;
    var g2: array<vec4<f32>, 16>;
    for (var j = 0u; j < NJ; j++) {
        let pb = b * 3u * NJ + 3u * j;
        let rot = rodrigues(vec3<f32>(c_pose[pb], c_pose[pb + 1u], c_pose[pb + 2u]));
        if j > 0u {
            let fb = b * 4u * NF4 + (j - 1u) * 9u;
            c_feat[fb] = rot[0].x - 1.0;
            c_feat[fb + 1u] = rot[0].y;
            c_feat[fb + 2u] = rot[0].z;
            c_feat[fb + 3u] = rot[1].x;
            c_feat[fb + 4u] = rot[1].y - 1.0;
            c_feat[fb + 5u] = rot[1].z;
            c_feat[fb + 6u] = rot[2].x;
            c_feat[fb + 7u] = rot[2].y;
            c_feat[fb + 8u] = rot[2].z - 1.0;
        }
        var r0: vec4<f32>;
        var r1: vec4<f32>;
        var r2: vec4<f32>;
        if j == 0u {
            r0 = vec4<f32>(rot[0], rest[0].x);
            r1 = vec4<f32>(rot[1], rest[0].y);
            r2 = vec4<f32>(rot[2], rest[0].z);
        } else {
            let par = cp.parents[j / 4u][j % 4u];
            let t = rest[j] - rest[par];
            // Local rows L_k = [R_j row k | t_k]; G_j row i = Σ_k G_par[i][k] L_k + (0,0,0,G_par[i].w).
            let l0 = vec4<f32>(rot[0], t.x);
            let l1 = vec4<f32>(rot[1], t.y);
            let l2 = vec4<f32>(rot[2], t.z);
            let p0 = g0[par];
            let p1 = g1[par];
            let p2 = g2[par];
            r0 = p0.x * l0 + p0.y * l1 + p0.z * l2 + vec4<f32>(0.0, 0.0, 0.0, p0.w);
            r1 = p1.x * l0 + p1.y * l1 + p1.z * l2 + vec4<f32>(0.0, 0.0, 0.0, p1.w);
            r2 = p2.x * l0 + p2.y * l1 + p2.z * l2 + vec4<f32>(0.0, 0.0, 0.0, p2.w);
        }
        g0[j] = r0;
        g1[j] = r1;
        g2[j] = r2;
        let jb = (b * NJ + j) * 3u;
        c_joints[jb] = r0.w + tr.x;
        c_joints[jb + 1u] = r1.w + tr.y;
        c_joints[jb + 2u] = r2.w + tr.z;
        let rj = rest[j];
        c_a[jb] = r0 - vec4<f32>(0.0, 0.0, 0.0, dot(r0.xyz, rj));
        c_a[jb + 1u] = r1 - vec4<f32>(0.0, 0.0, 0.0, dot(r1.xyz, rj));
        c_a[jb + 2u] = r2 - vec4<f32>(0.0, 0.0, 0.0, dot(r2.xyz, rj));
    }
    c_feat[b * 4u * NF4 + 135u] = 0.0;
}

// ---- skin -----------------------------------------------------------------

struct SkinParams {
    // batch * num_verts
    n: u32,
    num_verts: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> sp: SkinParams;
// [1 + NB][V] vec4: v_template then shapedirs per beta.
@group(0) @binding(1) var<storage, read> s_shape: array<vec4<f32>>;
// [136][V] vec4: posedirs per pose feature.
@group(0) @binding(2) var<storage, read> s_posedirs: array<vec4<f32>>;
// [V][16] as 4 vec4 per vertex.
@group(0) @binding(3) var<storage, read> s_weights: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> s_betas: array<f32>;
@group(0) @binding(5) var<storage, read> s_trans: array<f32>;
@group(0) @binding(6) var<storage, read> s_a: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> s_feat: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> s_verts: array<f32>;

@compute @workgroup_size(256)
fn skin(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if i >= sp.n {
        return;
    }
    let nv = sp.num_verts;
    let b = i / nv;
    let v = i - b * nv;
    var pos = s_shape[v].xyz;
    for (var l = 0u; l < NB; l++) {
        pos += s_shape[(1u + l) * nv + v].xyz * s_betas[b * NB + l];
    }
    for (var q = 0u; q < NF4; q++) {
        let f = s_feat[b * NF4 + q];
        let base = 4u * q * nv + v;
        pos += s_posedirs[base].xyz * f.x + s_posedirs[base + nv].xyz * f.y
            + s_posedirs[base + 2u * nv].xyz * f.z + s_posedirs[base + 3u * nv].xyz * f.w;
    }
    var t0 = vec4<f32>(0.0);
    var t1 = vec4<f32>(0.0);
    var t2 = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        let w = s_weights[v * 4u + q];
        let ab = (b * NJ + 4u * q) * 3u;
        t0 += w.x * s_a[ab] + w.y * s_a[ab + 3u] + w.z * s_a[ab + 6u] + w.w * s_a[ab + 9u];
        t1 += w.x * s_a[ab + 1u] + w.y * s_a[ab + 4u] + w.z * s_a[ab + 7u] + w.w * s_a[ab + 10u];
        t2 += w.x * s_a[ab + 2u] + w.y * s_a[ab + 5u] + w.z * s_a[ab + 8u] + w.w * s_a[ab + 11u];
    }
    let h = vec4<f32>(pos, 1.0);
    s_verts[i * 3u] = dot(t0, h) + s_trans[b * 3u];
    s_verts[i * 3u + 1u] = dot(t1, h) + s_trans[b * 3u + 1u];
    s_verts[i * 3u + 2u] = dot(t2, h) + s_trans[b * 3u + 2u];
}

// ---- keypoints21 ----------------------------------------------------------

struct KeypointParams {
    // batch * 21
    n: u32,
    num_verts: u32,
    _pad0: u32,
    _pad1: u32,
    // Source of keypoint k: joint k if < 16, else vertex k − 16 (21 used).
    source: array<vec4<u32>, 6>,
}

@group(0) @binding(0) var<uniform> kp: KeypointParams;
@group(0) @binding(1) var<storage, read> k_joints: array<f32>;
@group(0) @binding(2) var<storage, read> k_verts: array<f32>;
@group(0) @binding(3) var<storage, read_write> k_out: array<f32>;

@compute @workgroup_size(64)
fn keypoints21(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= kp.n {
        return;
    }
    let b = i / 21u;
    let k = i - b * 21u;
    let src = kp.source[k / 4u][k % 4u];
    var x: vec3<f32>;
    if src < NJ {
        let o = (b * NJ + src) * 3u;
        x = vec3<f32>(k_joints[o], k_joints[o + 1u], k_joints[o + 2u]);
    } else {
        let o = (b * kp.num_verts + src - NJ) * 3u;
        x = vec3<f32>(k_verts[o], k_verts[o + 1u], k_verts[o + 2u]);
    }
    k_out[i * 3u] = x.x;
    k_out[i * 3u + 1u] = x.y;
    k_out[i * 3u + 2u] = x.z;
}

// ---- skin_blocked (v2, CPU adapters) ---------------------------------------
// v2 `skin_blocked`: the same math, each invocation computing an R×C block
// (R = 4 batch items × C = 4 vertices). On llvmpipe every storage load with
// a computed address is a per-lane scalar loop, so loads, not FMAs, set the
// speed: blocking shares each blend-shape and weight load over R batch
// items and each feature, beta and A load over C vertices, ~4x fewer loads
// per vertex than `skin`. Out-of-range items/vertices read clamped indices
// and skip their stores. On GPUs `skin` (coalesced, little register
// pressure) is the one to use.

const R: u32 = 4u;
const C: u32 = 4u;

@compute @workgroup_size(64)
fn skin_blocked(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let nv = sp.num_verts;
    let batch = sp.n / nv;
    let vgroups = (nv + C - 1u) / C;
    let bg = i / vgroups;
    if bg * R >= batch {
        return;
    }
    let vg = i - bg * vgroups;
    var bs: array<u32, 4>;
    var vs: array<u32, 4>;
    for (var r = 0u; r < R; r++) {
        bs[r] = min(bg * R + r, batch - 1u);
    }
    for (var c = 0u; c < C; c++) {
        vs[c] = min(vg * C + c, nv - 1u);
    }
    // pos[r * C + c]: v_posed of batch item r, vertex c.
    var pos: array<vec3<f32>, 16>;
    for (var c = 0u; c < C; c++) {
        let t = s_shape[vs[c]].xyz;
        for (var r = 0u; r < R; r++) {
            pos[r * C + c] = t;
        }
    }
    for (var l = 0u; l < NB; l++) {
        var beta: array<f32, 4>;
        for (var r = 0u; r < R; r++) {
            beta[r] = s_betas[bs[r] * NB + l];
        }
        for (var c = 0u; c < C; c++) {
            let d = s_shape[(1u + l) * nv + vs[c]].xyz;
            for (var r = 0u; r < R; r++) {
                pos[r * C + c] += d * beta[r];
            }
        }
    }
    for (var q = 0u; q < NF4; q++) {
        var f: array<vec4<f32>, 4>;
        for (var r = 0u; r < R; r++) {
            f[r] = s_feat[bs[r] * NF4 + q];
        }
        for (var c = 0u; c < C; c++) {
            let base = 4u * q * nv + vs[c];
            let d0 = s_posedirs[base].xyz;
            let d1 = s_posedirs[base + nv].xyz;
            let d2 = s_posedirs[base + 2u * nv].xyz;
            let d3 = s_posedirs[base + 3u * nv].xyz;
            for (var r = 0u; r < R; r++) {
                pos[r * C + c] += d0 * f[r].x + d1 * f[r].y + d2 * f[r].z + d3 * f[r].w;
            }
        }
    }
    // Weights of the C vertices, 16 per vertex.
    var w: array<vec4<f32>, 16>;
    for (var c = 0u; c < C; c++) {
        for (var q = 0u; q < 4u; q++) {
            w[c * 4u + q] = s_weights[vs[c] * 4u + q];
        }
    }
    for (var r = 0u; r < R; r++) {
        let b = bs[r];
        var t0: array<vec4<f32>, 4>;
        var t1: array<vec4<f32>, 4>;
        var t2: array<vec4<f32>, 4>;
        for (var j = 0u; j < NJ; j++) {
            let ab = (b * NJ + j) * 3u;
            let a0 = s_a[ab];
            let a1 = s_a[ab + 1u];
            let a2 = s_a[ab + 2u];
            for (var c = 0u; c < C; c++) {
                let wj = w[c * 4u + j / 4u][j % 4u];
                t0[c] += wj * a0;
                t1[c] += wj * a1;
                t2[c] += wj * a2;
            }
        }
        if bg * R + r >= batch {
            break;
        }
        let tr = vec3<f32>(s_trans[b * 3u], s_trans[b * 3u + 1u], s_trans[b * 3u + 2u]);
        for (var c = 0u; c < C; c++) {
            let v = vg * C + c;
            if v < nv {
                let h = vec4<f32>(pos[r * C + c], 1.0);
                let o = (b * nv + v) * 3u;
                s_verts[o] = dot(t0[c], h) + tr.x;
                s_verts[o + 1u] = dot(t1[c], h) + tr.y;
                s_verts[o + 2u] = dot(t2[c], h) + tr.z;
            }
        }
    }
}
