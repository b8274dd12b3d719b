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

// v2 `pack_t4` (vs v1 `pack`, one output vec4 from four scalar loads): for a
// transposed source whose row count is a multiple of 4 (a Linear weight
// [N, K] packed as B = Wᵀ with K % 4 == 0), one invocation moves a 4 x 4
// block: 4 aligned vec4 loads of source rows (4 columns of the output, 4
// output rows each), transposed in registers, 4 vec4 stores. On llvmpipe
// a storage access with a per-lane address is a loop over the lanes, so
// this needs 8 accesses per 16 elements where v1 needed 20.
@group(0) @binding(1) var<storage, read> src4: array<vec4<f32>>;

@compute @workgroup_size(64)
fn pack_t4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    let rows4 = p.rows / 4u;
    if i >= rows4 * p.cols4 {
        return;
    }
    let batch = p.batch_base + wid.z;
    let rb = i / p.cols4;
    let c4 = i % p.cols4;
    // Source row `col` holds output column col; its vec4 rb covers output
    // rows 4rb..4rb+3. Columns past `cols` are zero padding.
    let base4 = batch * (p.src_batch / 4u);
    var q: array<vec4<f32>, 4> = array<vec4<f32>, 4>();
    for (var j = 0u; j < 4u; j++) {
        let col = c4 * 4u + j;
        let v = src4[base4 + min(col, p.cols - 1u) * rows4 + rb];
        q[j] = select(vec4<f32>(0.0), v, col < p.cols);
    }
    let out = batch * p.dst_batch + rb * 4u * p.cols4 + c4;
    dst[out] = vec4<f32>(q[0].x, q[1].x, q[2].x, q[3].x);
    dst[out + p.cols4] = vec4<f32>(q[0].y, q[1].y, q[2].y, q[3].y);
    dst[out + 2u * p.cols4] = vec4<f32>(q[0].z, q[1].z, q[2].z, q[3].z);
    dst[out + 3u * p.cols4] = vec4<f32>(q[0].w, q[1].w, q[2].w, q[3].w);
}
