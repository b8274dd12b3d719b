// Batched matmul for CPU adapters without subgroup operations, C = act(A @ B + bias).
//
// v3 register (vs v1 naive): the v4 tile without subgroupBroadcast. A
// workgroup of 8 invocations computes a 16 x 32 tile of C; lane l owns output
// columns 4l..4l+3 and all 16 rows, keeping 16 vec4 accumulators in
// registers. Each lane loads the 16 A rows itself (vec4s over 4 consecutive
// k), so per 4 k-steps it issues 20 vec4 loads for 64 vec4 FMAs, against 6
// in v4's 16-row tile, where lanes share A through the subgroup (measured on
// lavapipe: 0.5 flop per instruction, v4 1.3 to 1.7). Barrier-free, no
// workgroup memory. Same packed operand layout and parameters as v4.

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

// acc += A[r, k..k+3] (as `ar`) times the 4 B rows k..k+3.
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
fn matmul_register(@builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(local_invocation_index) lane: u32) {
    let batch = p.batch_base + wid.z;
    let m0 = wid.y * 16u;
    let col4 = wid.x * 8u + lane;
    var b_off = batch * p.b_batch + min(col4, p.ldb4 - 1u);
    let a_first = batch * p.a_batch;
    let last_row = p.m - 1u;
    var a_rows: array<u32, 16>;
    for (var r = 0u; r < 16u; r++) {
        a_rows[r] = a_first + min(m0 + r, last_row) * p.lda4;
    }

    var acc: array<vec4<f32>, 16>;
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
