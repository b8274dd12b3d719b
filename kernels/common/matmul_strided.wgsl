// Parameters and bindings of the strided-operand matmuls (matmul_naive,
// matmul_tiled): A and B are read in place through their strides, either
// storage order.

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
