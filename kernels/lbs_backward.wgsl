// Backward of MANO linear blend skinning (kernels/lbs.wgsl), and of the
// 21-keypoint gather. Deterministic: every sum is one invocation's loop in a
// fixed order, no atomics.
//
// Given d vertices [B, 778, 3] (dV) and/or d joints [B, 16, 3] (dJo), four
// stages per batch (the last alone when only dJo is given):
// v1 `chain_forward`: one invocation per batch item; recomputes the rest
//    joints, Rodrigues and the chain as `lbs.wgsl`'s `chain` does and writes
//    A_j (3 row vec4s) and the pose features, which the forward keeps private.
// v1 `vertex_grads`: one invocation per (batch item, vertex), vertex fastest;
//    recomputes v_posed (h = [v_posed; 1]) and T_v = Σ_j w_vj A_j, and writes
//    h and d v_posed = T_v[:, :3]ᵀ dV.
// v1 `reduce`: one invocation per (batch item, task), task fastest (so a
//    workgroup shares its batch item's rows), each a loop over the 778
//    vertices: task j < 16 is dA_j = Σ_v w_vj dV_v h_vᵀ (3 vec4 rows); the
//    next 34 are d feature (4 at a time) = posedirsᵀ d v_posed; the next 3
//    d β (4 at a time, of v_shaped's direct dependence) = shapedirsᵀ d v_posed;
//    the last is Σ_v dV_v (for d trans).
// v1 `chain_backward`: one invocation per batch item; back through
//    A_j = [M_j | t_j − M_j J_j], the chain G_j = G_parent [R_j | J_j − J_parent]
//    (children first), the pose features and Rodrigues, to d pose, d β (the
//    reduced part plus the rest joints' J_shapedirsᵀ dJ) and d trans.
// v1 `keypoints21_backward`: one invocation per (batch item, source row:
//    778 vertices then 16 joints), summing the gradients of the keypoints
//    copied from that row.
// v2 `vertex_grads_blocked`, `reduce_blocked`: v1's per-vertex and reduce
//    stages blocked over 4 batch items for CPU adapters (see their section).
//
// Matrices are WGSL mat3x3 (column-major): m[c][r] is row r, column c.

//! include common/mano_chain.wgsl
//! include common/mano_blend.wgsl

// Per batch item in `reduce`'s output, in vec4s: dA (16 × 3 rows), d feature
// (34), d β (3, the last half used), Σ dV (1).
const RED_DA: u32 = 0u;
const RED_FEAT: u32 = 48u;
const RED_BETA: u32 = 82u;
const RED_TRANS: u32 = 85u;
const RED4: u32 = 86u;
// Tasks per batch item in `reduce`.
const TASKS: u32 = 54u;

// ---- shared by chain_forward and chain_backward ---------------------------

struct ChainParams {
    batch: u32,
    // chain_backward: whether the reduced vertex gradients / dJo are bound.
    has_verts: u32,
    has_joints: u32,
    _pad: u32,
    // Parent of each joint (joint 0's entry is unused).
    parents: array<vec4<u32>, 4>,
}

// Bindings 0-2: cp, the pose and the betas (common/mano_chain.wgsl).
// [1 + NB][NJ] vec4: J_template then J_shapedirs per beta.
@group(0) @binding(3) var<storage, read> c_jblend: array<vec4<f32>>;

// ---- chain_forward ----------------------------------------------------------

// [B][NJ][3] rows of A.
@group(0) @binding(4) var<storage, read_write> chain_a: array<vec4<f32>>;
// [B][136] pose features.
@group(0) @binding(5) var<storage, read_write> chain_feat: array<f32>;

@compute @workgroup_size(64)
fn chain_forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if !chain_and_store(b) {
        return;
    }
}

// ---- chain_backward -------------------------------------------------------

// [B][RED4] vec4 from `reduce` (a dummy when has_verts is 0).
@group(0) @binding(4) var<storage, read> k_red: array<vec4<f32>>;
// [B][NJ][3] dJo (a dummy when has_joints is 0).
@group(0) @binding(5) var<storage, read> k_djoints: array<f32>;
@group(0) @binding(6) var<storage, read_write> k_dpose: array<f32>;
@group(0) @binding(7) var<storage, read_write> k_dbetas: array<f32>;
@group(0) @binding(8) var<storage, read_write> k_dtrans: array<f32>;

@compute @workgroup_size(64)
fn chain_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if b >= cp.batch {
        return;
    }
    run_chain(b);
    let rb = b * RED4;
    var dm: array<mat3x3<f32>, 16> = array<mat3x3<f32>, 16>();
    var dt: array<vec3<f32>, 16> = array<vec3<f32>, 16>();
    var dj: array<vec3<f32>, 16> = array<vec3<f32>, 16>();
    var dtrans = vec3<f32>(0.0);
    if cp.has_verts != 0u {
        dtrans = k_red[rb + RED_TRANS].xyz;
    }
    // A_j = [M_j | t_j − M_j J_j], joints_j = t_j + trans.
    for (var j = 0u; j < NJ; j++) {
        var djo = vec3<f32>(0.0);
        if cp.has_joints != 0u {
            let o = (b * NJ + j) * 3u;
            djo = vec3<f32>(k_djoints[o], k_djoints[o + 1u], k_djoints[o + 2u]);
        }
        dtrans += djo;
        var d_rows = mat3x3<f32>();
        var d_at = vec3<f32>(0.0);
        if cp.has_verts != 0u {
            let o = rb + RED_DA + 3u * j;
            let a0 = k_red[o];
            let a1 = k_red[o + 1u];
            let a2 = k_red[o + 2u];
            d_rows = transpose(mat3x3<f32>(a0.xyz, a1.xyz, a2.xyz));
            d_at = vec3<f32>(a0.w, a1.w, a2.w);
        }
        dm[j] = d_rows - outer(d_at, rest[j]);
        dt[j] = d_at + djo;
        dj[j] = -(transpose(gm[j]) * d_at);
    }
    // Children before parents (every parent has a smaller index).
    for (var j = NJ - 1u; j > 0u; j--) {
        let p = parent_of(j);
        let mpt = transpose(gm[p]);
        var d_rot = mpt * dm[j];
        dm[p] += dm[j] * transpose(rot[j]) + outer(dt[j], rest[j] - rest[p]);
        dt[p] += dt[j];
        let d_local = mpt * dt[j];
        dj[j] += d_local;
        dj[p] -= d_local;
        if cp.has_verts != 0u {
            // Feature (j − 1)·9 + 3 i + c is (R_j − I)[i][c].
            let fb = (rb + RED_FEAT) * 4u + (j - 1u) * 9u;
            var rows: array<vec3<f32>, 3> = array<vec3<f32>, 3>();
            for (var i = 0u; i < 3u; i++) {
                let f = fb + 3u * i;
                rows[i] = vec3<f32>(k_red[f / 4u][f % 4u], k_red[(f + 1u) / 4u][(f + 1u) % 4u],
                                    k_red[(f + 2u) / 4u][(f + 2u) % 4u]);
            }
            d_rot += transpose(mat3x3<f32>(rows[0], rows[1], rows[2]));
        }
        let dr = rodrigues_backward(axis_angle(b, j), d_rot);
        let o = b * 3u * NJ + 3u * j;
        k_dpose[o] = dr.x;
        k_dpose[o + 1u] = dr.y;
        k_dpose[o + 2u] = dr.z;
    }
    // G_0 = [R_0 | J_0].
    dj[0] += dt[0];
    let dr0 = rodrigues_backward(axis_angle(b, 0u), dm[0]);
    k_dpose[b * 3u * NJ] = dr0.x;
    k_dpose[b * 3u * NJ + 1u] = dr0.y;
    k_dpose[b * 3u * NJ + 2u] = dr0.z;
    // J = J_template + J_shapedirs·β.
    for (var l = 0u; l < NB; l++) {
        var g = 0.0;
        if cp.has_verts != 0u {
            g = k_red[rb + RED_BETA + l / 4u][l % 4u];
        }
        for (var j = 0u; j < NJ; j++) {
            g += dot(c_jblend[(1u + l) * NJ + j].xyz, dj[j]);
        }
        k_dbetas[b * NB + l] = g;
    }
    k_dtrans[b * 3u] = dtrans.x;
    k_dtrans[b * 3u + 1u] = dtrans.y;
    k_dtrans[b * 3u + 2u] = dtrans.z;
}

// ---- vertex_grads ---------------------------------------------------------

// n = batch * num_verts.
@group(0) @binding(0) var<uniform> vp: VertexParams;
// Bindings 1-4: the blend shapes, weights and betas (common/mano_blend.wgsl).
@group(0) @binding(5) var<storage, read> blend_feat: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> blend_a: array<vec4<f32>>;
// [B][V][3] dV.
@group(0) @binding(7) var<storage, read> v_dverts: array<f32>;
// [B][V] vec4 outputs: [v_posed; 1] and (d v_posed, 0).
@group(0) @binding(8) var<storage, read_write> v_h: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> v_dposed: array<vec4<f32>>;

@compute @workgroup_size(256)
fn vertex_grads(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if i >= vp.n {
        return;
    }
    let nv = vp.num_verts;
    let b = i / nv;
    let v = i - b * nv;
    let pos = posed_vertex(b, v, nv);
    let t = skin_transform(b, v);
    let g = vec3<f32>(v_dverts[i * 3u], v_dverts[i * 3u + 1u], v_dverts[i * 3u + 2u]);
    v_h[i] = vec4<f32>(pos, 1.0);
    v_dposed[i] = vec4<f32>(t[0].xyz * g.x + t[1].xyz * g.y + t[2].xyz * g.z, 0.0);
}

// ---- reduce ---------------------------------------------------------------

// n = batch * TASKS invocations (`reduce`) or the batch (`reduce_blocked`).
@group(0) @binding(0) var<uniform> rp: VertexParams;
@group(0) @binding(1) var<storage, read> r_shape: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> r_posedirs: array<vec4<f32>>;
// [V][16]
@group(0) @binding(3) var<storage, read> r_weights: array<f32>;
@group(0) @binding(4) var<storage, read> r_dverts: array<f32>;
@group(0) @binding(5) var<storage, read> r_h: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> r_dposed: array<vec4<f32>>;
// [B][RED4] vec4
@group(0) @binding(7) var<storage, read_write> r_out: array<vec4<f32>>;

@compute @workgroup_size(64)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
          @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= rp.n {
        return;
    }
    let nv = rp.num_verts;
    let b = i / TASKS;
    let task = i - b * TASKS;
    let vb = b * nv;
    let ob = b * RED4;
    if task < NJ {
        // dA_j = Σ_v w_vj dV_v h_vᵀ
        var a0 = vec4<f32>(0.0);
        var a1 = vec4<f32>(0.0);
        var a2 = vec4<f32>(0.0);
        for (var v = 0u; v < nv; v++) {
            let w = r_weights[v * NJ + task];
            let h = r_h[vb + v] * w;
            let o = (vb + v) * 3u;
            a0 += h * r_dverts[o];
            a1 += h * r_dverts[o + 1u];
            a2 += h * r_dverts[o + 2u];
        }
        r_out[ob + RED_DA + 3u * task] = a0;
        r_out[ob + RED_DA + 3u * task + 1u] = a1;
        r_out[ob + RED_DA + 3u * task + 2u] = a2;
    } else if task < NJ + NF4 {
        // Features 4q..4q+3: Σ_v posedirs[k][v] · d v_posed_v (row 135 is zero).
        let q = task - NJ;
        var acc = vec4<f32>(0.0);
        for (var v = 0u; v < nv; v++) {
            let d = r_dposed[vb + v];
            let base = 4u * q * nv + v;
            acc += vec4<f32>(dot(r_posedirs[base], d), dot(r_posedirs[base + nv], d),
                             dot(r_posedirs[base + 2u * nv], d), dot(r_posedirs[base + 3u * nv], d));
        }
        r_out[ob + RED_FEAT + q] = acc;
    } else if task < NJ + NF4 + 3u {
        // Betas 4q..4q+3 (10 and 11 do not exist: their rows are clamped and dropped).
        let q = task - NJ - NF4;
        var acc = vec4<f32>(0.0);
        var rows: array<u32, 4> = array<u32, 4>();
        for (var c = 0u; c < 4u; c++) {
            rows[c] = (1u + min(4u * q + c, NB - 1u)) * nv;
        }
        for (var v = 0u; v < nv; v++) {
            let d = r_dposed[vb + v];
            acc += vec4<f32>(dot(r_shape[rows[0] + v], d), dot(r_shape[rows[1] + v], d),
                             dot(r_shape[rows[2] + v], d), dot(r_shape[rows[3] + v], d));
        }
        if q == 2u {
            acc = vec4<f32>(acc.xy, 0.0, 0.0);
        }
        r_out[ob + RED_BETA + q] = acc;
    } else {
        var acc = vec3<f32>(0.0);
        for (var v = 0u; v < nv; v++) {
            let o = (vb + v) * 3u;
            acc += vec3<f32>(r_dverts[o], r_dverts[o + 1u], r_dverts[o + 2u]);
        }
        r_out[ob + RED_TRANS] = vec4<f32>(acc, 0.0);
    }
}

// ---- vertex_grads_blocked, reduce_blocked (v3, CPU adapters) ---------------
// v2 (vs v1): the same math with each invocation sharing its loads over a
// block, for llvmpipe, where every storage load with a computed address is
// a per-lane scalar loop (see `skin_blocked` in lbs.wgsl). On GPUs the v1
// kernels (coalesced, little register pressure) are the ones to use.
// `vertex_grads_blocked`: R = 4 batch items × C = 4 vertices per invocation
//    (blend-shape and weight loads shared over the batch items, A and beta
//    loads over the vertices). Out-of-range items/vertices read clamped
//    indices and skip their stores.
// `reduce_blocked`: per quad of batch items, 53 tasks, task fastest: 16
//    (batch item, 4 joints) dA tasks reading a vec4 of weights per vertex,
//    the first of each item also summing dV; 34 feature quads and 3 beta
//    quads each for the 4 batch items at once.
// v3 (vs v2), as `skin_blocked`'s v3: the pose blend comes in from a matmul
//    (binding 2 of `vertex_grads_blocked`), and so does d feature =
//    posedirs · d v_posed (binding 2 of `reduce_blocked`, [B][34] vec4): the
//    34 feature tasks copy it into their slots, and only the 3 beta quads
//    still project onto directions here.

const TASKS_BLOCKED: u32 = 53u;

// vertex_grads_blocked: bindings 1-4 (2 the pose blend) and 6 as
// `vertex_grads`'s, then these (there is no feature binding).
@group(0) @binding(5) var<storage, read> vb_dverts: array<f32>;
@group(0) @binding(7) var<storage, read_write> vb_h: array<vec4<f32>>;
// [B][BW] d v_posed in the pose blend's layout (common/mano_blend.wgsl);
// the padding stays as the launcher zeroed it.
@group(0) @binding(8) var<storage, read_write> vb_dposed: array<f32>;

@compute @workgroup_size(64)
fn vertex_grads_blocked(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let nv = vp.num_verts;
    let batch = vp.n / nv;
    var blk = VertexBlock();
    vertex_block(i, nv, batch, &blk);
    for (var r = 0u; r < blk.rows; r++) {
        // Rotation rows of T_v (the translation column does not reach
        // d v_posed).
        var t = block_transforms(&blk, r);
        let b = blk.items[r];
        for (var c = 0u; c < C; c++) {
            let v = blk.vg * C + c;
            if v < nv {
                let o = b * nv + v;
                let g = vec3<f32>(vb_dverts[o * 3u], vb_dverts[o * 3u + 1u], vb_dverts[o * 3u + 2u]);
                vb_h[o] = vec4<f32>(blk.pos[r * C + c], 1.0);
                let d = t[3u * c].xyz * g.x + t[3u * c + 1u].xyz * g.y + t[3u * c + 2u].xyz * g.z;
                let e = b * blend_width(nv) + 3u * v;
                vb_dposed[e] = d.x;
                vb_dposed[e + 1u] = d.y;
                vb_dposed[e + 2u] = d.z;
            }
        }
    }
}

// reduce_blocked: bindings as `reduce`'s, but 2 holds d feature [B][34] vec4,
// 3 the weights as 4 vec4 per vertex and 6 d v_posed as [B][BW].
@group(0) @binding(2) var<storage, read> rb_dfeat: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> rb_weights: array<vec4<f32>>;
// [B][BW] d v_posed (vertex_grads_blocked's).
@group(0) @binding(6) var<storage, read> rb_dposed: array<f32>;

@compute @workgroup_size(64)
fn reduce_blocked(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let batch = rp.n;
    let nv = rp.num_verts;
    let bg = i / TASKS_BLOCKED;
    if bg * R >= batch {
        return;
    }
    let task = i - bg * TASKS_BLOCKED;
    if task < R * 4u {
        let b = bg * R + task / 4u;
        if b >= batch {
            return;
        }
        let jq = task % 4u;
        let vb = b * nv;
        // acc[3 jj + c]: row c of dA for joint 4 jq + jj.
        var acc: array<vec4<f32>, 12> = array<vec4<f32>, 12>();
        var sum_dv = vec3<f32>(0.0);
        for (var v = 0u; v < nv; v++) {
            let w = rb_weights[v * 4u + jq];
            let h = r_h[vb + v];
            let o = (vb + v) * 3u;
            let g = vec3<f32>(r_dverts[o], r_dverts[o + 1u], r_dverts[o + 2u]);
            sum_dv += g;
            for (var jj = 0u; jj < 4u; jj++) {
                let hw = h * w[jj];
                acc[3u * jj] += hw * g.x;
                acc[3u * jj + 1u] += hw * g.y;
                acc[3u * jj + 2u] += hw * g.z;
            }
        }
        let ob = b * RED4 + RED_DA + 12u * jq;
        for (var k = 0u; k < 12u; k++) {
            r_out[ob + k] = acc[k];
        }
        if jq == 0u {
            r_out[b * RED4 + RED_TRANS] = vec4<f32>(sum_dv, 0.0);
        }
        return;
    }
    if task < R * 4u + NF4 {
        let q = task - R * 4u;
        for (var r = 0u; r < R; r++) {
            let b = bg * R + r;
            if b < batch {
                r_out[b * RED4 + RED_FEAT + q] = rb_dfeat[b * NF4 + q];
            }
        }
        return;
    }
    var bs: array<u32, 4> = array<u32, 4>();
    for (var r = 0u; r < R; r++) {
        bs[r] = min(bg * R + r, batch - 1u);
    }
    // Betas 4q..4q+3 (10 and 11 do not exist: their rows are clamped and dropped).
    let q = task - R * 4u - NF4;
    var rows: array<u32, 4> = array<u32, 4>();
    for (var c = 0u; c < 4u; c++) {
        rows[c] = (1u + min(4u * q + c, NB - 1u)) * nv;
    }
    var acc: array<vec4<f32>, 4> = array<vec4<f32>, 4>();
    for (var v = 0u; v < nv; v++) {
        let d0 = r_shape[rows[0] + v];
        let d1 = r_shape[rows[1] + v];
        let d2 = r_shape[rows[2] + v];
        let d3 = r_shape[rows[3] + v];
        for (var r = 0u; r < R; r++) {
            let e = bs[r] * blend_width(nv) + 3u * v;
            let d = vec4<f32>(rb_dposed[e], rb_dposed[e + 1u], rb_dposed[e + 2u], 0.0);
            acc[r] += vec4<f32>(dot(d0, d), dot(d1, d), dot(d2, d), dot(d3, d));
        }
    }
    for (var r = 0u; r < R; r++) {
        if bg * R + r < batch {
            var a = acc[r];
            if q == 2u {
                a = vec4<f32>(a.xy, 0.0, 0.0);
            }
            r_out[bs[r] * RED4 + RED_BETA + q] = a;
        }
    }
}

// ---- keypoints21_backward -------------------------------------------------

//! include common/mano_keypoints.wgsl

// [B][21][3]
@group(0) @binding(1) var<storage, read> p_dkp: array<f32>;
@group(0) @binding(2) var<storage, read_write> p_dverts: array<f32>;
@group(0) @binding(3) var<storage, read_write> p_djoints: array<f32>;

@compute @workgroup_size(64)
fn keypoints21_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= kp.n {
        return;
    }
    let nv = kp.num_verts;
    let rows = nv + NJ;
    let b = i / rows;
    let r = i - b * rows;
    // Source ids: joints are 0..16, vertex v is 16 + v.
    var src = NJ + r;
    if r >= nv {
        src = r - nv;
    }
    var g = vec3<f32>(0.0);
    for (var k = 0u; k < 21u; k++) {
        if keypoint_source(k) == src {
            let o = (b * 21u + k) * 3u;
            g += vec3<f32>(p_dkp[o], p_dkp[o + 1u], p_dkp[o + 2u]);
        }
    }
    if r < nv {
        let o = (b * nv + r) * 3u;
        p_dverts[o] = g.x;
        p_dverts[o + 1u] = g.y;
        p_dverts[o + 2u] = g.z;
    } else {
        let o = (b * NJ + r - nv) * 3u;
        p_djoints[o] = g.x;
        p_djoints[o + 1u] = g.y;
        p_djoints[o + 2u] = g.z;
    }
}
