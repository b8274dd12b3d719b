// Parameters of the conv3d backward kernels (conv3d_backward,
// conv3d_backward_v3_dw_volumes): one layout for every dx and dw entry point.

struct Params {
    n: u32,
    cin: u32,
    cout: u32,
    // Channel blocks of 4: input channels (dx_x4c4, pack_weights_t) or
    // output channels (dw_rows3x3).
    n_blk: u32,
    // Input volume, zero padding on all sides, kernel extent.
    d: u32, h: u32, w: u32,
    pad: u32,
    kd: u32, kh: u32, kw: u32,
    // Elements (relu_mask*, pack_weights_t).
    count: u32,
    // Output volume.
    od: u32, oh: u32, ow: u32,
    // Blocks along x of what an invocation writes or walks.
    n_xb: u32,
    // dw / sum_partials: chunks, rows or columns (or, for sum_partials, input
    // chunks) per chunk, length of one partial row, rows or columns in all.
    n_chunks: u32,
    chunk: u32,
    n_out: u32,
    total: u32,
}
