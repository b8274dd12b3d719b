// Batched matmul for GPUs, C = act(op(A) @ op(B) + bias): shared-memory tiling.
//
// tiled (vs naive): a 16 x 16 workgroup computes a 64 x 64 block of C.
// Per step it stages a 64 x 16 slab of A and a 16 x 64 slab of B in workgroup
// memory (each thread loads 4 + 4 elements, coalesced along whichever axis is
// contiguous in memory, so transposed operands need no copy), then every
// thread accumulates a 4 x 4 micro-tile from it: 8 shared loads per 16 FMAs
// instead of 2 global loads per FMA. The micro-tile is strided (rows ty + 16i,
// columns tx + 16j) so that shared reads are conflict-free and the final
// stores are coalesced. Out-of-range elements are staged as zeros.
// On lavapipe this is correct but slow (barriers are coroutine switches and
// shared memory is scalarised); it is the GPU default.

//! include common/activation.wgsl
//! include common/matmul_strided.wgsl

const BM: u32 = 64u;
const BN: u32 = 64u;
const BK: u32 = 16u;
// Row stride of the staged slabs: one word of padding keeps the transposing
// stores from hitting a single bank.
const LDS: u32 = 65u;

var<workgroup> a_tile: array<f32, 1040>; // BK * LDS, indexed [k][m]
var<workgroup> b_tile: array<f32, 1040>; // BK * LDS, indexed [k][n]

@compute @workgroup_size(16, 16)
fn matmul_tiled(@builtin(workgroup_id) wid: vec3<u32>,
                @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(local_invocation_index) tid: u32) {
    let batch = p.batch_base + wid.z;
    let m0 = wid.y * BM;
    let n0 = wid.x * BN;
    let a_base = batch * p.a_batch;
    let b_base = batch * p.b_batch;
    let trans_a = (p.flags & 1u) != 0u;
    let trans_b = (p.flags & 2u) != 0u;

    var acc: array<vec4<f32>, 4> = array<vec4<f32>, 4>();
    for (var k0 = 0u; k0 < p.k; k0 += BK) {
        for (var i = 0u; i < 4u; i++) {
            let idx = tid + 256u * i;
            // A slab element (mm, kk): consecutive threads walk the contiguous axis.
            var mm = idx / BK;
            var kk = idx % BK;
            if trans_a {
                mm = idx % BM;
                kk = idx / BM;
            }
            let row = m0 + mm;
            let ka = k0 + kk;
            var va = 0.0;
            if row < p.m && ka < p.k {
                if trans_a {
                    va = a[a_base + ka * p.m + row];
                } else {
                    va = a[a_base + row * p.k + ka];
                }
            }
            a_tile[kk * LDS + mm] = va;

            // B slab element (kk, nn).
            var nn = idx % BN;
            var kb = idx / BN;
            if trans_b {
                nn = idx / BK;
                kb = idx % BK;
            }
            let col = n0 + nn;
            let kg = k0 + kb;
            var vb = 0.0;
            if col < p.n && kg < p.k {
                if trans_b {
                    vb = b[b_base + col * p.k + kg];
                } else {
                    vb = b[b_base + kg * p.n + col];
                }
            }
            b_tile[kb * LDS + nn] = vb;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let ar = kk * LDS + lid.y;
            let br = kk * LDS + lid.x;
            let av = vec4(a_tile[ar], a_tile[ar + 16u], a_tile[ar + 32u], a_tile[ar + 48u]);
            let bv = vec4(b_tile[br], b_tile[br + 16u], b_tile[br + 32u], b_tile[br + 48u]);
            acc[0] = fma(vec4(av.x), bv, acc[0]);
            acc[1] = fma(vec4(av.y), bv, acc[1]);
            acc[2] = fma(vec4(av.z), bv, acc[2]);
            acc[3] = fma(vec4(av.w), bv, acc[3]);
        }
        workgroupBarrier();
    }

    let has_bias = (p.flags & 4u) != 0u;
    for (var i = 0u; i < 4u; i++) {
        let row = m0 + lid.y + 16u * i;
        if row >= p.m {
            continue;
        }
        for (var j = 0u; j < 4u; j++) {
            let col = n0 + lid.x + 16u * j;
            if col < p.n {
                var v = acc[i][j];
                if has_bias {
                    v += bias[col];
                }
                c[batch * p.c_batch + row * p.n + col] = activate(v, (p.flags >> 8u) & 15u);
            }
        }
    }
}
