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

//! include common/mano_chain.wgsl
//! include common/mano_blend.wgsl

// ---- chain ----------------------------------------------------------------

struct ChainParams {
    batch: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    // Parent of each joint (joint 0's entry is unused).
    parents: array<vec4<u32>, 4>,
}

// Bindings 0-2: cp, the pose and the betas (common/mano_chain.wgsl).
@group(0) @binding(3) var<storage, read> c_trans: array<f32>;
// [1 + NB][NJ] vec4: J_template then J_shapedirs per beta.
@group(0) @binding(4) var<storage, read> c_jblend: array<vec4<f32>>;
// [B][NJ][3] rows of A.
@group(0) @binding(5) var<storage, read_write> chain_a: array<vec4<f32>>;
// [B][136] pose features.
@group(0) @binding(6) var<storage, read_write> chain_feat: array<f32>;
// [B][NJ][3] posed joints + trans.
@group(0) @binding(7) var<storage, read_write> c_joints: array<f32>;

@compute @workgroup_size(64)
fn chain(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if !chain_and_store(b) {
        return;
    }
    // Posed joints: the translation of G_j, plus trans.
    let tr = vec3<f32>(c_trans[b * 3u], c_trans[b * 3u + 1u], c_trans[b * 3u + 2u]);
    for (var j = 0u; j < NJ; j++) {
        let jt = gt[j] + tr;
        let jb = (b * NJ + j) * 3u;
        c_joints[jb] = jt.x;
        c_joints[jb + 1u] = jt.y;
        c_joints[jb + 2u] = jt.z;
    }
}

// ---- skin -----------------------------------------------------------------

// n = batch * num_verts.
@group(0) @binding(0) var<uniform> sp: VertexParams;
// Bindings 1-4: the blend shapes, weights and betas (common/mano_blend.wgsl).
@group(0) @binding(5) var<storage, read> s_trans: array<f32>;
@group(0) @binding(6) var<storage, read> blend_a: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> blend_feat: array<vec4<f32>>;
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
    let h = vec4<f32>(posed_vertex(b, v, nv), 1.0);
    let t = skin_transform(b, v);
    s_verts[i * 3u] = dot(t[0], h) + s_trans[b * 3u];
    s_verts[i * 3u + 1u] = dot(t[1], h) + s_trans[b * 3u + 1u];
    s_verts[i * 3u + 2u] = dot(t[2], h) + s_trans[b * 3u + 2u];
}

// ---- keypoints21 ----------------------------------------------------------

//! include common/mano_keypoints.wgsl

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
    let src = keypoint_source(k);
    var x: vec3<f32> = vec3<f32>();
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

// ---- skin_blocked (v3, CPU adapters) ---------------------------------------
// v2 `skin_blocked` (vs v1 `skin`): the same math, each invocation computing
// an R×C block (R = 4 batch items × C = 4 vertices). On llvmpipe every
// storage load with a computed address is a per-lane scalar loop, so loads,
// not FMAs, set the speed: blocking shares each blend-shape and weight load
// over R batch items and each feature, beta and A load over C vertices, ~4x
// fewer loads per vertex than `skin`.
// v3 (vs v2): the pose blend Σ_k feature_k posedirs_k, ~80% of v2's loads,
// comes in at binding 2 from a matmul of the features [B, 136] with the
// posedirs [136, V·4] (the launcher runs it between `chain` and this), where
// the register-tiled matmul loads 16x less per multiply-add. lbs
// [960, 778, 3] on llvmpipe: see src/ops/lbs.rs.
// Out-of-range items/vertices read clamped indices and skip their stores. On
// GPUs `skin` (coalesced, little register pressure) is the one to use.
// Bindings 1-6 as `skin`'s (2 holding the pose blend), the vertices at 7.

@group(0) @binding(7) var<storage, read_write> sb_verts: array<f32>;

@compute @workgroup_size(64)
fn skin_blocked(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let nv = sp.num_verts;
    let batch = sp.n / nv;
    var blk = VertexBlock();
    vertex_block(i, nv, batch, &blk);
    for (var r = 0u; r < blk.rows; r++) {
        var t = block_transforms(&blk, r);
        let b = blk.items[r];
        let tr = vec3<f32>(s_trans[b * 3u], s_trans[b * 3u + 1u], s_trans[b * 3u + 2u]);
        for (var c = 0u; c < C; c++) {
            let v = blk.vg * C + c;
            if v < nv {
                let h = vec4<f32>(blk.pos[r * C + c], 1.0);
                let o = (b * nv + v) * 3u;
                sb_verts[o] = dot(t[3u * c], h) + tr.x;
                sb_verts[o + 1u] = dot(t[3u * c + 1u], h) + tr.y;
                sb_verts[o + 2u] = dot(t[3u * c + 2u], h) + tr.z;
            }
        }
    }
}
