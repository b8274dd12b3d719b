// Batched matmul for CPU adapters (Mesa lavapipe): barrier-free register
// tiles that share A through subgroupBroadcast. C = act(A @ B + bias).
//
// Why this shape: llvmpipe runs the 8 invocations of a subgroup as one 8-wide
// SIMD vector, and every storage load with a non-constant address becomes a
// per-lane scalar loop with a bounds check per component (~30 instructions
// per vec4 per lane). The FMAs are cheap; the loads are the cost. So each
// element is loaded exactly once per subgroup and reused from registers:
//
//   v1 naive: one output per invocation, two scalar loads per FMA.
//   v4 (this): one workgroup = one subgroup of 8 lanes computes a 16 x 32
//      tile. Lane l owns output columns 4l..4l+3 (one vec4 of B per k) and
//      loads the A rows l and l+8 as vec4s over 4 consecutive k; every lane
//      then reads row r's 4 k-values with subgroupBroadcast (a register
//      shuffle, no memory). Per 4 k-steps a lane issues 6 vec4 loads for 64
//      vec4 FMAs. No workgroup memory, no barriers (a barrier is a coroutine
//      switch on llvmpipe).
//
// Operand layout (the launcher packs A and B into it when they are not
// already): A row-major [M, lda4 * 4], B row-major [kp, ldb4 * 4], both in
// vec4 units, with kp = lda4 * 4 a multiple of 4 and zero padding in the
// padded columns of A and rows of B. Rows beyond M and columns beyond ldb4
// are clamped to valid data (their results are discarded), so no load needs
// a branch. Stores are scalar and clipped to [M, N]: C need not be padded.
// The workgroup size must fit in one subgroup: the launcher only uses this
// kernel where the adapter's minimum subgroup size is at least 8.

struct Params {
    m: u32,
    n: u32,
    // Padded inner dimension (multiple of 4).
    kp: u32,
    // bit 2: add bias; bits 8..11: activation (0 none, 1 relu, 2 gelu, 3 sigmoid, 4 tanh).
    flags: u32,
    // Batch strides: A and B in vec4 units, C in floats.
    a_batch: u32,
    b_batch: u32,
    c_batch: u32,
    // First batch of this dispatch (batches beyond 65535 take several).
    batch_base: u32,
    // Row strides of A and B in vec4 units.
    lda4: u32,
    ldb4: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
@group(0) @binding(4) var<storage, read> bias: array<f32>;

fn gelu_tanh(x: f32) -> f32 {
    let inner = clamp(0.7978845608028654 * (x + 0.044715 * x * x * x), -15.0, 15.0);
    return 0.5 * x * (1.0 + tanh(inner));
}

fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        return 1.0 / (1.0 + exp(-x));
    }
    let e = exp(x);
    return e / (1.0 + e);
}

fn activate(x: f32) -> f32 {
    switch (p.flags >> 8u) & 15u {
        case 1u: { return max(x, 0.0); }
        case 2u: { return gelu_tanh(x); }
        case 3u: { return sigmoid(x); }
        case 4u: { return tanh(clamp(x, -15.0, 15.0)); }
        default: { return x; }
    }
}

// acc += A[r, k..k+3] (broadcast as `ar`) times the 4 B rows k..k+3.
fn rank4_update(acc: vec4<f32>, ar: vec4<f32>, b0: vec4<f32>, b1: vec4<f32>, b2: vec4<f32>,
                b3: vec4<f32>) -> vec4<f32> {
    var s = fma(vec4(ar.x), b0, acc);
    s = fma(vec4(ar.y), b1, s);
    s = fma(vec4(ar.z), b2, s);
    return fma(vec4(ar.w), b3, s);
}

fn store_row(c_base: u32, row: u32, col: u32, v: vec4<f32>, bias4: vec4<f32>) {
    if row >= p.m {
        return;
    }
    for (var j = 0u; j < 4u; j++) {
        if col + j < p.n {
            c[c_base + row * p.n + col + j] = activate(v[j] + bias4[j]);
        }
    }
}

@compute @workgroup_size(8)
fn matmul_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(subgroup_invocation_id) lane: u32) {
    let batch = p.batch_base + wid.z;
    let m0 = wid.y * 16u;
    let col4 = wid.x * 8u + lane;
    var b_off = batch * p.b_batch + min(col4, p.ldb4 - 1u);
    let a_row = batch * p.a_batch + min(m0 + lane, p.m - 1u) * p.lda4;
    let a_row8 = batch * p.a_batch + min(m0 + lane + 8u, p.m - 1u) * p.lda4;

    var acc: array<vec4<f32>, 16>;
    let ldb = p.ldb4;
    for (var k4 = 0u; k4 < p.kp / 4u; k4++) {
        let lo = a[a_row + k4];
        let hi = a[a_row8 + k4];
        let b0 = b[b_off];
        let b1 = b[b_off + ldb];
        let b2 = b[b_off + 2u * ldb];
        let b3 = b[b_off + 3u * ldb];
        b_off += 4u * ldb;
        acc[0] = rank4_update(acc[0], subgroupBroadcast(lo, 0u), b0, b1, b2, b3);
        acc[1] = rank4_update(acc[1], subgroupBroadcast(lo, 1u), b0, b1, b2, b3);
        acc[2] = rank4_update(acc[2], subgroupBroadcast(lo, 2u), b0, b1, b2, b3);
        acc[3] = rank4_update(acc[3], subgroupBroadcast(lo, 3u), b0, b1, b2, b3);
        acc[4] = rank4_update(acc[4], subgroupBroadcast(lo, 4u), b0, b1, b2, b3);
        acc[5] = rank4_update(acc[5], subgroupBroadcast(lo, 5u), b0, b1, b2, b3);
        acc[6] = rank4_update(acc[6], subgroupBroadcast(lo, 6u), b0, b1, b2, b3);
        acc[7] = rank4_update(acc[7], subgroupBroadcast(lo, 7u), b0, b1, b2, b3);
        acc[8] = rank4_update(acc[8], subgroupBroadcast(hi, 0u), b0, b1, b2, b3);
        acc[9] = rank4_update(acc[9], subgroupBroadcast(hi, 1u), b0, b1, b2, b3);
        acc[10] = rank4_update(acc[10], subgroupBroadcast(hi, 2u), b0, b1, b2, b3);
        acc[11] = rank4_update(acc[11], subgroupBroadcast(hi, 3u), b0, b1, b2, b3);
        acc[12] = rank4_update(acc[12], subgroupBroadcast(hi, 4u), b0, b1, b2, b3);
        acc[13] = rank4_update(acc[13], subgroupBroadcast(hi, 5u), b0, b1, b2, b3);
        acc[14] = rank4_update(acc[14], subgroupBroadcast(hi, 6u), b0, b1, b2, b3);
        acc[15] = rank4_update(acc[15], subgroupBroadcast(hi, 7u), b0, b1, b2, b3);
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
