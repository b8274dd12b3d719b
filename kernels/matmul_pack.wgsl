// Operand packing for the register-tiled CPU matmuls (matmul_register,
// matmul_subgroup): copies a [rows, cols] matrix, optionally stored
// transposed, into a row-major [rows_p, cols4 * 4] copy whose padding (rows
// >= rows, columns >= cols) is zero, so those kernels read whole vec4s with
// no edge handling and no transpose logic in their inner loop.
//
// One invocation per output vec4, four scalar loads. The copy is
// O(rows * cols) against the matmul's O(M * N * K); the launcher skips it
// when an operand is already in this layout.

struct Params {
    rows: u32,
    cols: u32,
    rows_p: u32,
    cols4: u32,
    // bit 0: the source is stored transposed, as [cols, rows].
    flags: u32,
    // Source batch stride in floats, destination batch stride in vec4s.
    src_batch: u32,
    dst_batch: u32,
    batch_base: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;

fn element(base: u32, r: u32, col: u32) -> f32 {
    if r >= p.rows || col >= p.cols {
        return 0.0;
    }
    if (p.flags & 1u) != 0u {
        return src[base + col * p.rows + r];
    }
    return src[base + r * p.cols + col];
}

@compute @workgroup_size(64)
fn pack(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    if i >= p.rows_p * p.cols4 {
        return;
    }
    let batch = p.batch_base + wid.z;
    let r = i / p.cols4;
    let col = (i % p.cols4) * 4u;
    let base = batch * p.src_batch;
    dst[batch * p.dst_batch + i] = vec4(element(base, r, col), element(base, r, col + 1u),
                                        element(base, r, col + 2u), element(base, r, col + 3u));
}
