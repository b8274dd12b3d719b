// Batched matmul for CPU adapters (Mesa lavapipe): barrier-free register
// tiles that share A through subgroupBroadcast. C = act(A @ B + bias).
//
// Why this shape: llvmpipe runs the 8 invocations of a subgroup as one 8-wide
// SIMD vector, and every storage load with a non-constant address becomes a
// per-lane scalar loop with a bounds check per component: a vec4 load costs
// ~300 instructions for the subgroup, a vec4 FMA 8 (llvmpipe emits mul + add).
// The loads are the cost, so each element is loaded once per subgroup and
// reused from registers:
//
//   naive: one output per invocation, two scalar loads per FMA
//      (~0.05 flop per executed instruction on lavapipe).
//   subgroup (this, vs naive): one workgroup = one subgroup of 8 lanes computes an R x 32
//      tile, R = 16 or 32 rows. Lane l owns output columns 4l..4l+3 (one vec4
//      of B per k) and loads the A rows l, l+8, ... as vec4s over 4
//      consecutive k; every lane then reads row r's 4 k-values with
//      subgroupBroadcast (a register shuffle, no memory). Per 4 k-steps a lane
//      issues 4 + R/8 vec4 loads for 4R vec4 FMAs. No workgroup memory, no
//      barriers (a barrier is a coroutine switch on llvmpipe). Measured at
//      512x512x256: 1.3 flop/instruction with R = 16, 1.7 with R = 32 (more
//      accumulators than registers, but the spills are cheaper than the
//      loads they save); the launcher uses R = 16 only when M <= 16.
//
// Operand layout (the launcher packs A and B into it when they are not
// already): A row-major [M, lda4 * 4], B row-major [kp, ldb4 * 4], both in
// vec4 units, with kp = lda4 * 4 a multiple of 4 and zero padding in the
// padded columns of A and rows of B. Rows beyond M and columns beyond ldb4
// are clamped to valid data (their results are discarded), so no load needs
// a branch. Stores are scalar and clipped to [M, N]: C need not be padded.
// The workgroup size must fit in one subgroup: the launcher only uses this
// kernel where the adapter's minimum subgroup size is at least 8.

//! include common/matmul_packed.wgsl

// Shared by both entry points: the offset of this lane's first B vec4, the
// A row this lane loads for tile rows 8j..8j+7, and the bias of its columns.
fn b_column(wid: vec3<u32>, lane: u32) -> u32 {
    return (p.batch_base + wid.z) * p.b_batch + min(wid.x * 8u + lane, p.ldb4 - 1u);
}

fn a_row(wid: vec3<u32>, m0: u32, lane: u32, j: u32) -> u32 {
    return (p.batch_base + wid.z) * p.a_batch + min(m0 + lane + 8u * j, p.m - 1u) * p.lda4;
}

fn bias_vec4(col: u32) -> vec4<f32> {
    if (p.flags & 4u) == 0u {
        return vec4(0.0);
    }
    let last = p.n - 1u;
    return vec4(bias[min(col, last)], bias[min(col + 1u, last)], bias[min(col + 2u, last)],
                bias[min(col + 3u, last)]);
}

@compute @workgroup_size(8)
fn matmul_subgroup_16(@builtin(workgroup_id) wid: vec3<u32>,
                      @builtin(subgroup_invocation_id) lane: u32) {
    let m0 = wid.y * 16u;
    var b_off = b_column(wid, lane);
    let row0 = a_row(wid, m0, lane, 0u);
    let row1 = a_row(wid, m0, lane, 1u);
    let ldb = p.ldb4;
    var acc: array<vec4<f32>, 16> = array<vec4<f32>, 16>();
    for (var k4 = 0u; k4 < p.kp / 4u; k4++) {
        let a0 = a[row0 + k4];
        let a1 = a[row1 + k4];
        let b0 = b[b_off];
        let b1 = b[b_off + ldb];
        let b2 = b[b_off + 2u * ldb];
        let b3 = b[b_off + 3u * ldb];
        b_off += 4u * ldb;
        acc[0] = rank4_update(acc[0], subgroupBroadcast(a0, 0u), b0, b1, b2, b3);
        acc[1] = rank4_update(acc[1], subgroupBroadcast(a0, 1u), b0, b1, b2, b3);
        acc[2] = rank4_update(acc[2], subgroupBroadcast(a0, 2u), b0, b1, b2, b3);
        acc[3] = rank4_update(acc[3], subgroupBroadcast(a0, 3u), b0, b1, b2, b3);
        acc[4] = rank4_update(acc[4], subgroupBroadcast(a0, 4u), b0, b1, b2, b3);
        acc[5] = rank4_update(acc[5], subgroupBroadcast(a0, 5u), b0, b1, b2, b3);
        acc[6] = rank4_update(acc[6], subgroupBroadcast(a0, 6u), b0, b1, b2, b3);
        acc[7] = rank4_update(acc[7], subgroupBroadcast(a0, 7u), b0, b1, b2, b3);
        acc[8] = rank4_update(acc[8], subgroupBroadcast(a1, 0u), b0, b1, b2, b3);
        acc[9] = rank4_update(acc[9], subgroupBroadcast(a1, 1u), b0, b1, b2, b3);
        acc[10] = rank4_update(acc[10], subgroupBroadcast(a1, 2u), b0, b1, b2, b3);
        acc[11] = rank4_update(acc[11], subgroupBroadcast(a1, 3u), b0, b1, b2, b3);
        acc[12] = rank4_update(acc[12], subgroupBroadcast(a1, 4u), b0, b1, b2, b3);
        acc[13] = rank4_update(acc[13], subgroupBroadcast(a1, 5u), b0, b1, b2, b3);
        acc[14] = rank4_update(acc[14], subgroupBroadcast(a1, 6u), b0, b1, b2, b3);
        acc[15] = rank4_update(acc[15], subgroupBroadcast(a1, 7u), b0, b1, b2, b3);
    }
    let col = (wid.x * 8u + lane) * 4u;
    let bias4 = bias_vec4(col);
    let c_base = (p.batch_base + wid.z) * p.c_batch;
    for (var r = 0u; r < 16u; r++) {
        store_row(c_base, m0 + r, col, acc[r], bias4);
    }
}

@compute @workgroup_size(8)
fn matmul_subgroup_32(@builtin(workgroup_id) wid: vec3<u32>,
                      @builtin(subgroup_invocation_id) lane: u32) {
    let m0 = wid.y * 32u;
    var b_off = b_column(wid, lane);
    let row0 = a_row(wid, m0, lane, 0u);
    let row1 = a_row(wid, m0, lane, 1u);
    let row2 = a_row(wid, m0, lane, 2u);
    let row3 = a_row(wid, m0, lane, 3u);
    let ldb = p.ldb4;
    var acc: array<vec4<f32>, 32> = array<vec4<f32>, 32>();
    for (var k4 = 0u; k4 < p.kp / 4u; k4++) {
        let a0 = a[row0 + k4];
        let a1 = a[row1 + k4];
        let a2 = a[row2 + k4];
        let a3 = a[row3 + k4];
        let b0 = b[b_off];
        let b1 = b[b_off + ldb];
        let b2 = b[b_off + 2u * ldb];
        let b3 = b[b_off + 3u * ldb];
        b_off += 4u * ldb;
        acc[0] = rank4_update(acc[0], subgroupBroadcast(a0, 0u), b0, b1, b2, b3);
        acc[1] = rank4_update(acc[1], subgroupBroadcast(a0, 1u), b0, b1, b2, b3);
        acc[2] = rank4_update(acc[2], subgroupBroadcast(a0, 2u), b0, b1, b2, b3);
        acc[3] = rank4_update(acc[3], subgroupBroadcast(a0, 3u), b0, b1, b2, b3);
        acc[4] = rank4_update(acc[4], subgroupBroadcast(a0, 4u), b0, b1, b2, b3);
        acc[5] = rank4_update(acc[5], subgroupBroadcast(a0, 5u), b0, b1, b2, b3);
        acc[6] = rank4_update(acc[6], subgroupBroadcast(a0, 6u), b0, b1, b2, b3);
        acc[7] = rank4_update(acc[7], subgroupBroadcast(a0, 7u), b0, b1, b2, b3);
        acc[8] = rank4_update(acc[8], subgroupBroadcast(a1, 0u), b0, b1, b2, b3);
        acc[9] = rank4_update(acc[9], subgroupBroadcast(a1, 1u), b0, b1, b2, b3);
        acc[10] = rank4_update(acc[10], subgroupBroadcast(a1, 2u), b0, b1, b2, b3);
        acc[11] = rank4_update(acc[11], subgroupBroadcast(a1, 3u), b0, b1, b2, b3);
        acc[12] = rank4_update(acc[12], subgroupBroadcast(a1, 4u), b0, b1, b2, b3);
        acc[13] = rank4_update(acc[13], subgroupBroadcast(a1, 5u), b0, b1, b2, b3);
        acc[14] = rank4_update(acc[14], subgroupBroadcast(a1, 6u), b0, b1, b2, b3);
        acc[15] = rank4_update(acc[15], subgroupBroadcast(a1, 7u), b0, b1, b2, b3);
        acc[16] = rank4_update(acc[16], subgroupBroadcast(a2, 0u), b0, b1, b2, b3);
        acc[17] = rank4_update(acc[17], subgroupBroadcast(a2, 1u), b0, b1, b2, b3);
        acc[18] = rank4_update(acc[18], subgroupBroadcast(a2, 2u), b0, b1, b2, b3);
        acc[19] = rank4_update(acc[19], subgroupBroadcast(a2, 3u), b0, b1, b2, b3);
        acc[20] = rank4_update(acc[20], subgroupBroadcast(a2, 4u), b0, b1, b2, b3);
        acc[21] = rank4_update(acc[21], subgroupBroadcast(a2, 5u), b0, b1, b2, b3);
        acc[22] = rank4_update(acc[22], subgroupBroadcast(a2, 6u), b0, b1, b2, b3);
        acc[23] = rank4_update(acc[23], subgroupBroadcast(a2, 7u), b0, b1, b2, b3);
        acc[24] = rank4_update(acc[24], subgroupBroadcast(a3, 0u), b0, b1, b2, b3);
        acc[25] = rank4_update(acc[25], subgroupBroadcast(a3, 1u), b0, b1, b2, b3);
        acc[26] = rank4_update(acc[26], subgroupBroadcast(a3, 2u), b0, b1, b2, b3);
        acc[27] = rank4_update(acc[27], subgroupBroadcast(a3, 3u), b0, b1, b2, b3);
        acc[28] = rank4_update(acc[28], subgroupBroadcast(a3, 4u), b0, b1, b2, b3);
        acc[29] = rank4_update(acc[29], subgroupBroadcast(a3, 5u), b0, b1, b2, b3);
        acc[30] = rank4_update(acc[30], subgroupBroadcast(a3, 6u), b0, b1, b2, b3);
        acc[31] = rank4_update(acc[31], subgroupBroadcast(a3, 7u), b0, b1, b2, b3);
    }
    let col = (wid.x * 8u + lane) * 4u;
    let bias4 = bias_vec4(col);
    let c_base = (p.batch_base + wid.z) * p.c_batch;
    for (var r = 0u; r < 32u; r++) {
        store_row(c_base, m0 + r, col, acc[r], bias4);
    }
}

// v3 `matmul_blocked_32` (vs v2 `matmul_subgroup_32`, same 32 x 32 tile,
// accumulators and broadcasts): both operands come in 4 x 4 blocks
// (matmul_pack.wgsl's pack_blocks), so a lane's operands for one 4-k step
// are two mat4x4 loads instead of 8 vec4 loads: A's block holds the 4 k
// values of its rows l, l+8, l+16, l+24 (column j = row l + 8j), B's block
// the 4 k rows of its 4 columns. On llvmpipe a storage access costs about
// the same per lane whether it moves 4 floats or 16 (docs/performance.md).
// Rows past M are zero blocks, so no load needs a clamp.
// A: [tiles * 8, kp / 4] blocks (a_batch in blocks); B: [kp / 4, ldb4]
// blocks (b_batch in blocks); lda4 = kp / 4.
@group(0) @binding(1) var<storage, read> a_blocks: array<mat4x4<f32>>;
@group(0) @binding(2) var<storage, read> b_blocks: array<mat4x4<f32>>;
@compute @workgroup_size(8)
fn matmul_blocked_32(@builtin(workgroup_id) wid: vec3<u32>,
                     @builtin(subgroup_invocation_id) lane: u32) {
    let batch = p.batch_base + wid.z;
    let k4n = p.lda4;
    var b_off = batch * p.b_batch + min(wid.x * 8u + lane, p.ldb4 - 1u);
    let a_off = batch * p.a_batch + (wid.y * 8u + lane) * k4n;
    var acc: array<vec4<f32>, 32> = array<vec4<f32>, 32>();
    for (var k4 = 0u; k4 < k4n; k4++) {
        let am = a_blocks[a_off + k4];
        let bm = b_blocks[b_off];
        b_off += p.ldb4;
        let b0 = bm[0];
        let b1 = bm[1];
        let b2 = bm[2];
        let b3 = bm[3];
        acc[0] = rank4_update(acc[0], subgroupBroadcast(am[0], 0u), b0, b1, b2, b3);
        acc[1] = rank4_update(acc[1], subgroupBroadcast(am[0], 1u), b0, b1, b2, b3);
        acc[2] = rank4_update(acc[2], subgroupBroadcast(am[0], 2u), b0, b1, b2, b3);
        acc[3] = rank4_update(acc[3], subgroupBroadcast(am[0], 3u), b0, b1, b2, b3);
        acc[4] = rank4_update(acc[4], subgroupBroadcast(am[0], 4u), b0, b1, b2, b3);
        acc[5] = rank4_update(acc[5], subgroupBroadcast(am[0], 5u), b0, b1, b2, b3);
        acc[6] = rank4_update(acc[6], subgroupBroadcast(am[0], 6u), b0, b1, b2, b3);
        acc[7] = rank4_update(acc[7], subgroupBroadcast(am[0], 7u), b0, b1, b2, b3);
        acc[8] = rank4_update(acc[8], subgroupBroadcast(am[1], 0u), b0, b1, b2, b3);
        acc[9] = rank4_update(acc[9], subgroupBroadcast(am[1], 1u), b0, b1, b2, b3);
        acc[10] = rank4_update(acc[10], subgroupBroadcast(am[1], 2u), b0, b1, b2, b3);
        acc[11] = rank4_update(acc[11], subgroupBroadcast(am[1], 3u), b0, b1, b2, b3);
        acc[12] = rank4_update(acc[12], subgroupBroadcast(am[1], 4u), b0, b1, b2, b3);
        acc[13] = rank4_update(acc[13], subgroupBroadcast(am[1], 5u), b0, b1, b2, b3);
        acc[14] = rank4_update(acc[14], subgroupBroadcast(am[1], 6u), b0, b1, b2, b3);
        acc[15] = rank4_update(acc[15], subgroupBroadcast(am[1], 7u), b0, b1, b2, b3);
        acc[16] = rank4_update(acc[16], subgroupBroadcast(am[2], 0u), b0, b1, b2, b3);
        acc[17] = rank4_update(acc[17], subgroupBroadcast(am[2], 1u), b0, b1, b2, b3);
        acc[18] = rank4_update(acc[18], subgroupBroadcast(am[2], 2u), b0, b1, b2, b3);
        acc[19] = rank4_update(acc[19], subgroupBroadcast(am[2], 3u), b0, b1, b2, b3);
        acc[20] = rank4_update(acc[20], subgroupBroadcast(am[2], 4u), b0, b1, b2, b3);
        acc[21] = rank4_update(acc[21], subgroupBroadcast(am[2], 5u), b0, b1, b2, b3);
        acc[22] = rank4_update(acc[22], subgroupBroadcast(am[2], 6u), b0, b1, b2, b3);
        acc[23] = rank4_update(acc[23], subgroupBroadcast(am[2], 7u), b0, b1, b2, b3);
        acc[24] = rank4_update(acc[24], subgroupBroadcast(am[3], 0u), b0, b1, b2, b3);
        acc[25] = rank4_update(acc[25], subgroupBroadcast(am[3], 1u), b0, b1, b2, b3);
        acc[26] = rank4_update(acc[26], subgroupBroadcast(am[3], 2u), b0, b1, b2, b3);
        acc[27] = rank4_update(acc[27], subgroupBroadcast(am[3], 3u), b0, b1, b2, b3);
        acc[28] = rank4_update(acc[28], subgroupBroadcast(am[3], 4u), b0, b1, b2, b3);
        acc[29] = rank4_update(acc[29], subgroupBroadcast(am[3], 5u), b0, b1, b2, b3);
        acc[30] = rank4_update(acc[30], subgroupBroadcast(am[3], 6u), b0, b1, b2, b3);
        acc[31] = rank4_update(acc[31], subgroupBroadcast(am[3], 7u), b0, b1, b2, b3);
    }
    let m0 = wid.y * 32u;
    let col = (wid.x * 8u + lane) * 4u;
    let bias4 = bias_vec4(col);
    let c_base = batch * p.c_batch;
    for (var r = 0u; r < 32u; r++) {
        store_row(c_base, m0 + r, col, acc[r], bias4);
    }
}
