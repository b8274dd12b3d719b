// Batched matmul for CPU adapters without subgroup operations, C = act(A @ B + bias).
//
// register (vs naive): the subgroup tile without subgroupBroadcast. A
// workgroup of 8 invocations computes a 16 x 32 tile of C; lane l owns output
// columns 4l..4l+3 and all 16 rows, keeping 16 vec4 accumulators in
// registers. Each lane loads the 16 A rows itself (vec4s over 4 consecutive
// k), so per 4 k-steps it issues 20 vec4 loads for 64 vec4 FMAs, against 6
// in matmul_subgroup's 16-row tile, where lanes share A through the subgroup (measured on
// lavapipe: 0.5 flop per instruction, subgroup 1.3 to 1.7). Barrier-free, no
// workgroup memory. Same packed operand layout and parameters as matmul_subgroup.

//! include common/matmul_packed.wgsl

@compute @workgroup_size(8)
fn matmul_register(@builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(local_invocation_index) lane: u32) {
    let batch = p.batch_base + wid.z;
    let m0 = wid.y * 16u;
    let col4 = wid.x * 8u + lane;
    var b_off = batch * p.b_batch + min(col4, p.ldb4 - 1u);
    let a_first = batch * p.a_batch;
    let last_row = p.m - 1u;
    var a_rows: array<u32, 16> = array<u32, 16>();
    for (var r = 0u; r < 16u; r++) {
        a_rows[r] = a_first + min(m0 + r, last_row) * p.lda4;
    }

    var acc: array<vec4<f32>, 16> = array<vec4<f32>, 16>();
    let ldb = p.ldb4;
    for (var k4 = 0u; k4 < p.kp / 4u; k4++) {
        let b0 = b[b_off];
        let b1 = b[b_off + ldb];
        let b2 = b[b_off + 2u * ldb];
        let b3 = b[b_off + 3u * ldb];
        b_off += 4u * ldb;
        for (var r = 0u; r < 16u; r++) {
            acc[r] = rank4_update(acc[r], a[a_rows[r] + k4], b0, b1, b2, b3);
        }
    }

    let col = col4 * 4u;
    var bias4 = vec4<f32>(0.0);
    if (p.flags & 4u) != 0u {
        let last = p.n - 1u;
        bias4 = vec4(bias[min(col, last)], bias[min(col + 1u, last)], bias[min(col + 2u, last)],
                     bias[min(col + 3u, last)]);
    }
    let c_base = batch * p.c_batch;
    for (var r = 0u; r < 16u; r++) {
        store_row(c_base, m0 + r, col, acc[r], bias4);
    }
}
