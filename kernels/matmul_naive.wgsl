// Batched matmul, C = act(op(A) @ op(B) + bias), op = optional transpose.
//
// naive: one output element per invocation, a straight dot product over K
// with both operands read through their (possibly transposed) strides. No
// reuse at all: two loads per FMA. It is the correctness baseline and the
// reference point for the speed-ups of tiled, register and subgroup.

//! include common/activation.wgsl
//! include common/matmul_strided.wgsl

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
    c[batch * p.c_batch + row * p.n + col] = activate(sum, (p.flags >> 8u) & 15u);
}
