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

// v3 `pack_blocks` (vs v1/v2, which write row-major vec4 rows): the 4 x 4
// block layout of matmul_subgroup.wgsl's v3 kernel, one mat4x4 per
// invocation. Column j of block i holds 4 consecutive columns of one logical
// row, row_j = base + j * step:
// - A mode (flags bit 1): block i = (tile g, lane l, k chunk c) with
//   i = (8 g + l) * cols4 + c, rows 32 g + l + 8 j (the A rows lane l of tile
//   g broadcasts), columns 4c..4c+3 (the k values of one 4-k step);
// - B mode: block i = (k chunk q, column chunk c) with i = q * cols4 + c, rows
//   4q + j (the 4 k rows of a step), columns 4c..4c+3 (a lane's 4 outputs).
// rows_p is the padded row count (32 * tiles in A mode, the padded K in B
// mode): a batch holds rows_p / 4 * cols4 blocks. Elements outside
// [rows, cols] are zero. Sources move as whole vec4s where the layout allows
// (pack_blocks: flags bit 2, row-major with cols % 4 == 0, or else
// transposed in B mode with rows % 4 == 0, so the 4 k rows of a column are
// one vec4), else as 16 scalars (pack_blocks_scalar).
@group(0) @binding(2) var<storage, read_write> dst16: array<mat4x4<f32>>;

fn block_row0(line: u32, a_mode: bool) -> u32 {
    if a_mode {
        return (line / 8u) * 32u + line % 8u;
    }
    return 4u * line;
}

// Block i of this invocation, or none past the end: its batch, first row,
// row step and first column.
struct Block {
    batch: u32,
    index: u32,
    row0: u32,
    step: u32,
    col0: u32,
}

fn block_of(wid: vec3<u32>, lid: u32, nwg: vec3<u32>) -> Block {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    let a_mode = (p.flags & 2u) != 0u;
    let line = i / p.cols4;
    return Block(p.batch_base + wid.z, i, block_row0(line, a_mode), select(1u, 8u, a_mode),
                 (i % p.cols4) * 4u);
}

fn store_block(blk: Block, q: mat4x4<f32>) {
    dst16[blk.batch * (p.dst_batch / 4u) + blk.index] = q;
}

// Whole vec4s from the source (flags bit 2 or 3).
@compute @workgroup_size(64)
fn pack_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let blk = block_of(wid, lid, nwg);
    if blk.index >= p.rows_p / 4u * p.cols4 {
        return;
    }
    let base = blk.batch * p.src_batch;
    var q = mat4x4<f32>();
    if (p.flags & 4u) != 0u {
        // Row-major, cols % 4 == 0: column j is one vec4 of row row_j.
        for (var j = 0u; j < 4u; j++) {
            let row = blk.row0 + j * blk.step;
            let at = base + min(row, p.rows - 1u) * p.cols + min(blk.col0, p.cols - 4u);
            q[j] = select(vec4<f32>(0.0), src4[at / 4u], row < p.rows && blk.col0 < p.cols);
        }
    } else {
        // Transposed [cols, rows], rows % 4 == 0, B mode: stored row col0 + t
        // holds this block's column t for the 4 rows row0..row0+3.
        var s: array<vec4<f32>, 4> = array<vec4<f32>, 4>();
        for (var t = 0u; t < 4u; t++) {
            let col = blk.col0 + t;
            let at = base + min(col, p.cols - 1u) * p.rows + min(blk.row0, p.rows - 4u);
            s[t] = select(vec4<f32>(0.0), src4[at / 4u], col < p.cols && blk.row0 < p.rows);
        }
        q = mat4x4<f32>(vec4(s[0].x, s[1].x, s[2].x, s[3].x), vec4(s[0].y, s[1].y, s[2].y, s[3].y),
                        vec4(s[0].z, s[1].z, s[2].z, s[3].z), vec4(s[0].w, s[1].w, s[2].w, s[3].w));
    }
    store_block(blk, q);
}

// Any layout, 16 scalar loads.
@compute @workgroup_size(64)
fn pack_blocks_scalar(@builtin(workgroup_id) wid: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32,
                      @builtin(num_workgroups) nwg: vec3<u32>) {
    let blk = block_of(wid, lid, nwg);
    if blk.index >= p.rows_p / 4u * p.cols4 {
        return;
    }
    let base = blk.batch * p.src_batch;
    var q = mat4x4<f32>();
    for (var j = 0u; j < 4u; j++) {
        let row = blk.row0 + j * blk.step;
        q[j] = vec4(element(base, row, blk.col0), element(base, row, blk.col0 + 1u),
                    element(base, row, blk.col0 + 2u), element(base, row, blk.col0 + 3u));
    }
    store_block(blk, q);
}

// `pack_blocks_a_t4`: A mode from a transposed A (stored [K, M], a gradient
// dyᵀ) with M % 4 == 0. The 4 rows 4q..4q+3 of a tile's row group j are
// consecutive in a stored row, so one invocation builds the blocks of lanes
// 4q..4q+3 together: 16 vec4 loads and 4 block stores per 64 elements, where
// pack_blocks_scalar needs 64 scalar loads. Invocation i = (tile g, lane
// quad q, k chunk c) with i = (2 g + q) * cols4 + c.
@compute @workgroup_size(64)
fn pack_blocks_a_t4(@builtin(workgroup_id) wid: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid;
    if i >= p.rows_p / 16u * p.cols4 {
        return;
    }
    let batch = p.batch_base + wid.z;
    let quad = i / p.cols4;
    let c = i % p.cols4;
    let g = quad / 2u;
    let q = quad % 2u;
    let base = batch * p.src_batch;
    // v[4 j + t]: rows 32g + 4q + 8j .. +3 at k = 4c + t.
    var v: array<vec4<f32>, 16> = array<vec4<f32>, 16>();
    for (var j = 0u; j < 4u; j++) {
        let r0 = 32u * g + 4u * q + 8u * j;
        for (var t = 0u; t < 4u; t++) {
            let k = 4u * c + t;
            let at = base + min(k, p.cols - 1u) * p.rows + min(r0, p.rows - 4u);
            v[4u * j + t] = select(vec4<f32>(0.0), src4[at / 4u], k < p.cols && r0 < p.rows);
        }
    }
    let out = batch * (p.dst_batch / 4u) + (8u * g + 4u * q) * p.cols4 + c;
    for (var u = 0u; u < 4u; u++) {
        var blk = mat4x4<f32>();
        for (var j = 0u; j < 4u; j++) {
            blk[j] = vec4(v[4u * j][u], v[4u * j + 1u][u], v[4u * j + 2u][u], v[4u * j + 3u][u]);
        }
        dst16[out + u * p.cols4] = blk;
    }
}
