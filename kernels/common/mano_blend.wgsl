// Blend shapes and skinning transforms per vertex, shared by lbs's `skin` /
// `skin_blocked` and lbs_backward's `vertex_grads` / `vertex_grads_blocked`
// (the backward recomputes v_posed and T_v as the forward does).
//
// The model's blend shapes and weights and the betas sit in binding slots
// 1-4 in every per-vertex stage, so they are bound here (slot 2 holds the
// posedirs for the v1 kernels, the pose blend for the blocked ones). The
// including kernel binds its uniform at 0 and, in its own slots:
//   blend_feat     [B][NF4] vec4 pose features (v1 only),
//   blend_a        [B][NJ][3] rows of A.

//! include common/mano.wgsl

// [1 + NB][V] vec4: v_template then shapedirs per beta.
@group(0) @binding(1) var<storage, read> blend_shape: array<vec4<f32>>;
// [136][V] vec4: posedirs per pose feature.
@group(0) @binding(2) var<storage, read> blend_posedirs: array<vec4<f32>>;
// [V][16] as 4 vec4 per vertex.
@group(0) @binding(3) var<storage, read> blend_weights: array<vec4<f32>>;
// [B][NB].
@group(0) @binding(4) var<storage, read> blend_betas: array<f32>;
// The v3 blocked kernels bind, in place of the posedirs, the pose blend
// Σ_k feature_k posedirs_k as [B][BW] floats (vertex v's xyz at 3v, BW =
// 3V padded to a multiple of 4), which a matmul of the pose features
// [B, 136] with the posedirs as rows [136, BW] computes: on CPU adapters
// that product was most of the skinning's loads.
@group(0) @binding(2) var<storage, read> blend_offsets: array<f32>;

// Row stride of the pose blend (and of the blocked backward's d v_posed).
fn blend_width(nv: u32) -> u32 {
    return (3u * nv + 3u) / 4u * 4u;
}

// Parameters of the per-vertex stages: an invocation count n (what it counts
// is said where each kernel binds these) and the vertices per hand.
struct VertexParams {
    n: u32,
    num_verts: u32,
    _pad0: u32,
    _pad1: u32,
}

// v_posed of vertex v of batch item b (nv vertices).
fn posed_vertex(b: u32, v: u32, nv: u32) -> vec3<f32> {
    var pos = blend_shape[v].xyz;
    for (var l = 0u; l < NB; l++) {
        pos += blend_shape[(1u + l) * nv + v].xyz * blend_betas[b * NB + l];
    }
    for (var q = 0u; q < NF4; q++) {
        let f = blend_feat[b * NF4 + q];
        let base = 4u * q * nv + v;
        pos += blend_posedirs[base].xyz * f.x + blend_posedirs[base + nv].xyz * f.y
            + blend_posedirs[base + 2u * nv].xyz * f.z + blend_posedirs[base + 3u * nv].xyz * f.w;
    }
    return pos;
}

// Rows of T_v = Σ_j w_vj A_j for vertex v of batch item b.
fn skin_transform(b: u32, v: u32) -> array<vec4<f32>, 3> {
    var t0 = vec4<f32>(0.0);
    var t1 = vec4<f32>(0.0);
    var t2 = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        let w = blend_weights[v * 4u + q];
        let ab = (b * NJ + 4u * q) * 3u;
        t0 += w.x * blend_a[ab] + w.y * blend_a[ab + 3u] + w.z * blend_a[ab + 6u] + w.w * blend_a[ab + 9u];
        t1 += w.x * blend_a[ab + 1u] + w.y * blend_a[ab + 4u] + w.z * blend_a[ab + 7u] + w.w * blend_a[ab + 10u];
        t2 += w.x * blend_a[ab + 2u] + w.y * blend_a[ab + 5u] + w.z * blend_a[ab + 8u] + w.w * blend_a[ab + 11u];
    }
    return array<vec4<f32>, 3>(t0, t1, t2);
}

// ---- blocked (CPU adapters) -------------------------------------------------
// One invocation computes an R×C block: R = 4 batch items × C = 4 vertices,
// so that each blend-shape and weight load serves R items and each feature,
// beta and A load C vertices (on llvmpipe every storage load with a computed
// address is a per-lane scalar loop). Out-of-range items and vertices read
// clamped indices; their stores are skipped.

const R: u32 = 4u;
const C: u32 = 4u;

struct VertexBlock {
    // Block of batch items and block of vertices.
    bg: u32,
    vg: u32,
    // How many of the R batch items are in the batch (0 past its end).
    rows: u32,
    // Their (clamped) batch items and vertices.
    items: array<u32, 4>,
    verts: array<u32, 4>,
    // [r * C + c]: v_posed of batch item r, vertex c of the block.
    pos: array<vec3<f32>, 16>,
    // Weights of the block's C vertices, 16 per vertex: [c * 4 + j / 4][j % 4].
    w: array<vec4<f32>, 16>,
}

// Block i of the B × nv grid (vertex blocks fastest) with its posed vertices
// (v_shaped plus the pose blend read from `blend_offsets`) and weights,
// written into `blk`. Pointers throughout: a block returned by value costs
// llvmpipe ~15% of the skinning (lbs [960, 778, 3]) in copies. A block past
// the batch gets rows = 0 and neither.
fn vertex_block(i: u32, nv: u32, batch: u32, blk: ptr<function, VertexBlock>) {
    if block_indices(i, nv, batch, blk) {
        shaped_block(blk, nv);
        for (var r = 0u; r < R; r++) {
            let o = (*blk).items[r] * blend_width(nv);
            for (var c = 0u; c < C; c++) {
                let e = o + 3u * (*blk).verts[c];
                (*blk).pos[r * C + c] += vec3<f32>(blend_offsets[e], blend_offsets[e + 1u],
                                                   blend_offsets[e + 2u]);
            }
        }
        weights_block(blk);
    }
}

// The block's batch items and vertices; false (rows = 0) past the batch.
fn block_indices(i: u32, nv: u32, batch: u32, blk: ptr<function, VertexBlock>) -> bool {
    let vgroups = (nv + C - 1u) / C;
    (*blk).bg = i / vgroups;
    if (*blk).bg * R >= batch {
        (*blk).rows = 0u;
        return false;
    }
    (*blk).rows = min(R, batch - (*blk).bg * R);
    (*blk).vg = i - (*blk).bg * vgroups;
    for (var r = 0u; r < R; r++) {
        (*blk).items[r] = min((*blk).bg * R + r, batch - 1u);
    }
    for (var c = 0u; c < C; c++) {
        (*blk).verts[c] = min((*blk).vg * C + c, nv - 1u);
    }
    return true;
}

// v_shaped = v_template + Σ_l β_l shapedirs_l of the block.
fn shaped_block(blk: ptr<function, VertexBlock>, nv: u32) {
    for (var c = 0u; c < C; c++) {
        let t = blend_shape[(*blk).verts[c]].xyz;
        for (var r = 0u; r < R; r++) {
            (*blk).pos[r * C + c] = t;
        }
    }
    for (var l = 0u; l < NB; l++) {
        var beta: array<f32, 4> = array<f32, 4>();
        for (var r = 0u; r < R; r++) {
            beta[r] = blend_betas[(*blk).items[r] * NB + l];
        }
        for (var c = 0u; c < C; c++) {
            let d = blend_shape[(1u + l) * nv + (*blk).verts[c]].xyz;
            for (var r = 0u; r < R; r++) {
                (*blk).pos[r * C + c] += d * beta[r];
            }
        }
    }
}

fn weights_block(blk: ptr<function, VertexBlock>) {
    for (var c = 0u; c < C; c++) {
        for (var q = 0u; q < 4u; q++) {
            (*blk).w[c * 4u + q] = blend_weights[(*blk).verts[c] * 4u + q];
        }
    }
}

// Rows of T_v = Σ_j w_vj A_j for the block's batch item r at its C vertices
// (a pointer, so that the block's weights are not copied): [3 c + k] is row
// k at vertex c.
fn block_transforms(blk: ptr<function, VertexBlock>, r: u32) -> array<vec4<f32>, 12> {
    let b = (*blk).items[r];
    var t: array<vec4<f32>, 12> = array<vec4<f32>, 12>();
    for (var j = 0u; j < NJ; j++) {
        let ab = (b * NJ + j) * 3u;
        let a0 = blend_a[ab];
        let a1 = blend_a[ab + 1u];
        let a2 = blend_a[ab + 2u];
        for (var c = 0u; c < C; c++) {
            let wj = (*blk).w[c * 4u + j / 4u][j % 4u];
            t[3u * c] += wj * a0;
            t[3u * c + 1u] += wj * a1;
            t[3u * c + 2u] += wj * a2;
        }
    }
    return t;
}
