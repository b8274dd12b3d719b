// Batched matmul, C = act(op(A) @ op(B) + bias), op = optional transpose.
//
// v1 naive: one output element per invocation, a straight dot product over K
// with both operands read through their (possibly transposed) strides. No
// reuse at all: two loads per FMA. It is the correctness baseline and the
// reference point for the speed-ups of v2..v4.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    // bit 0: A stored as [K, M]; bit 1: B stored as [N, K]; bit 2: add bias;
    // bits 8..11: activation (0 none, 1 relu, 2 gelu, 3 sigmoid, 4 tanh).
    flags: u32,
    // Batch strides in floats (0 for a broadcast operand).
    a_batch: u32,
    b_batch: u32,
    c_batch: u32,
    // First batch of this dispatch (batches beyond 65535 take several).
    batch_base: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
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

@compute @workgroup_size(8, 8)
fn matmul_naive(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(workgroup_id) wid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    if row >= p.m || col >= p.n {
        return;
    }
    let batch = p.batch_base + wid.z;
    // Element (row, i) of A and (i, col) of B are at a_base + i * a_step and
    // b_base + i * b_step in either storage order.
    var a_base = batch * p.a_batch + row * p.k;
    var a_step = 1u;
    if (p.flags & 1u) != 0u {
        a_base = batch * p.a_batch + row;
        a_step = p.m;
    }
    var b_base = batch * p.b_batch + col;
    var b_step = p.n;
    if (p.flags & 2u) != 0u {
        b_base = batch * p.b_batch + col * p.k;
        b_step = 1u;
    }
    var sum = 0.0;
    for (var i = 0u; i < p.k; i++) {
        sum = fma(a[a_base + i * a_step], b[b_base + i * b_step], sum);
    }
    if (p.flags & 4u) != 0u {
        sum += bias[col];
    }
    c[batch * p.c_batch + row * p.n + col] = activate(sum);
}
