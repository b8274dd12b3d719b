// Vector-quantiser nearest neighbour: x [N, D], codebook [K, D] ->
// dist [N, K] = max(||x||^2 - 2 x.c + ||c||^2, 0) and idx [N] = argmin over K
// (the lowest index on ties).
//
// r4c4, three entry points (one dispatch each; the norms are O((N + K) D), the
// distances O(N K D)):
// - sq_norms: ||row||^2 of a [R, D] matrix, one invocation per row.
// - distances_r4c4 / distances_r4c4_vec4: one invocation = 4 rows x 4 codes,
//   16 dot products accumulated over D (vec4 loads when D % 4 == 0: 8 loads
//   per 64 multiply-adds). The row block is the workgroup's y/z index, so the
//   4 x rows are the same for every lane of a workgroup, and lanes run over code
//   blocks. No workgroup memory (slow on lavapipe).
// - argmin_rows: one invocation per row scans its K distances in order with a
//   strict <, so the first minimum wins.
// - from_dots: the `matmul` variant's epilogue. The launcher computes the dot
//   products x.c with the matmul kernel (faster than these blocks on CPU
//   adapters, where every load is per lane and a larger register tile reuses
//   each loaded element more), and this turns them in place into distances,
//   one invocation per element.
// The expanded form can go slightly negative by rounding when x is on a code;
// it is clamped at 0 (ties at 0 then go to the lowest index).

//! include common/vq_params.wgsl

// sq_norms
@group(0) @binding(1) var<storage, read> m_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> norms_out: array<f32>;

// distances_r4c4 (scalar loads, any D)
@group(0) @binding(1) var<storage, read> xs: array<f32>;
@group(0) @binding(2) var<storage, read> cs: array<f32>;
// distances_r4c4_vec4 (D % 4 == 0)
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> c4: array<vec4<f32>>;
// both
@group(0) @binding(3) var<storage, read> x_norms: array<f32>;
@group(0) @binding(4) var<storage, read> c_norms: array<f32>;
@group(0) @binding(5) var<storage, read_write> dist: array<f32>;

// from_dots
@group(0) @binding(1) var<storage, read> fd_x_norms: array<f32>;
@group(0) @binding(2) var<storage, read> fd_c_norms: array<f32>;
@group(0) @binding(3) var<storage, read_write> fd_dist: array<f32>;

// argmin_rows
@group(0) @binding(1) var<storage, read> dist_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> idx_out: array<u32>;

@compute @workgroup_size(64)
fn sq_norms(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if r >= p.rows {
        return;
    }
    var s = 0.0;
    for (var i = 0u; i < p.d; i++) {
        let v = m_in[r * p.d + i];
        s += v * v;
    }
    norms_out[r] = s;
}

// 4x4 block of dot products, rows r0.., codes k0..
struct Block {
    a0: vec4<f32>,
    a1: vec4<f32>,
    a2: vec4<f32>,
    a3: vec4<f32>,
}

fn write_block(blk: Block, r0: u32, k0: u32) {
    var rows = array<vec4<f32>, 4>(blk.a0, blk.a1, blk.a2, blk.a3);
    for (var i = 0u; i < 4u; i++) {
        let r = r0 + i;
        if r >= p.n {
            break;
        }
        let xn = x_norms[r];
        for (var j = 0u; j < 4u; j++) {
            let kk = k0 + j;
            if kk < p.k {
                dist[r * p.k + kk] = max(xn - 2.0 * rows[i][j] + c_norms[kk], 0.0);
            }
        }
    }
}

// Row block index (uniform per workgroup) and code block index of a lane.
fn blocks(wid: vec3<u32>, lid: vec3<u32>, nwg: vec3<u32>) -> vec2<u32> {
    return vec2<u32>(wid.y + wid.z * nwg.y, wid.x * 64u + lid.x);
}

@compute @workgroup_size(64)
fn distances_r4c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = blocks(wid, lid, nwg);
    let r0 = b.x * 4u;
    let k0 = b.y * 4u;
    if r0 >= p.n || k0 >= p.k {
        return;
    }
    // Rows / codes past the end repeat the last one; their results are dropped.
    let xr = vec4<u32>(min(vec4<u32>(r0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(p.n - 1u))) * p.d;
    let cr = vec4<u32>(min(vec4<u32>(k0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(p.k - 1u))) * p.d;
    var blk = Block(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var i = 0u; i < p.d; i++) {
        let c = vec4<f32>(cs[cr.x + i], cs[cr.y + i], cs[cr.z + i], cs[cr.w + i]);
        blk.a0 += xs[xr.x + i] * c;
        blk.a1 += xs[xr.y + i] * c;
        blk.a2 += xs[xr.z + i] * c;
        blk.a3 += xs[xr.w + i] * c;
    }
    write_block(blk, r0, k0);
}

@compute @workgroup_size(64)
fn distances_r4c4_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                       @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = blocks(wid, lid, nwg);
    let r0 = b.x * 4u;
    let k0 = b.y * 4u;
    if r0 >= p.n || k0 >= p.k {
        return;
    }
    let d4 = p.d / 4u;
    let xr = vec4<u32>(min(vec4<u32>(r0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(p.n - 1u))) * d4;
    let cr = vec4<u32>(min(vec4<u32>(k0) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(p.k - 1u))) * d4;
    var blk = Block(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var i = 0u; i < d4; i++) {
        let c0 = c4[cr.x + i];
        let c1 = c4[cr.y + i];
        let c2 = c4[cr.z + i];
        let c3 = c4[cr.w + i];
        let x0 = x4[xr.x + i];
        let x1 = x4[xr.y + i];
        let x2 = x4[xr.z + i];
        let x3 = x4[xr.w + i];
        blk.a0 += vec4<f32>(dot(x0, c0), dot(x0, c1), dot(x0, c2), dot(x0, c3));
        blk.a1 += vec4<f32>(dot(x1, c0), dot(x1, c1), dot(x1, c2), dot(x1, c3));
        blk.a2 += vec4<f32>(dot(x2, c0), dot(x2, c1), dot(x2, c2), dot(x2, c3));
        blk.a3 += vec4<f32>(dot(x3, c0), dot(x3, c1), dot(x3, c2), dot(x3, c3));
    }
    write_block(blk, r0, k0);
}

@compute @workgroup_size(64)
fn argmin_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if r >= p.n {
        return;
    }
    var best = dist_in[r * p.k];
    var best_at = 0u;
    for (var j = 1u; j < p.k; j++) {
        let v = dist_in[r * p.k + j];
        if v < best {
            best = v;
            best_at = j;
        }
    }
    idx_out[r] = best_at;
}

@compute @workgroup_size(64)
fn from_dots(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if e >= p.n * p.k {
        return;
    }
    let r = e / p.k;
    let j = e - r * p.k;
    fd_dist[e] = max(fd_x_norms[r] - 2.0 * fd_dist[e] + fd_c_norms[j], 0.0);
}
