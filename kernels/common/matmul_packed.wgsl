// Parameters, bindings and the register-tile steps shared by the
// packed-operand matmuls (matmul_register, matmul_subgroup).
//
// Operand layout (the launcher packs A and B into it): A row-major
// [M, lda4 * 4], B row-major [kp, ldb4 * 4], both in vec4 units.

//! include common/activation.wgsl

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
            c[c_base + row * p.n + col + j] = activate(v[j] + bias4[j], (p.flags >> 8u) & 15u);
        }
    }
}
