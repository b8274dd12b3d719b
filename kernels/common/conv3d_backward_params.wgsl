// Backward of conv3d (zero padding P on all sides, stride (SD, SH, SW),
// PyTorch layouts as in conv3d.wgsl): g = the gradient of the pre-activation
// output [N, Cout, OD, OH, OW] (the fused ReLU's mask already applied by
// relu_mask),
//   dx[n,ci,z,y,x]      = sum_{co,kz,ky,kx} w[co,ci,kz,ky,kx] * g[n,co,oz,oy,ox]
//                         over the taps where oz = (z+P-kz)/SD is a whole number
//                         (likewise oy, ox); with stride 1, g[n,co,z+P-kz,y+P-ky,x+P-kx]
//   dw[co,ci,kz,ky,kx]  = sum_{n,z,y,x} g[n,co,z,y,x] * x[n,ci,z*SD+kz-P,y*SH+ky-P,x*SW+kx-P]
//   db[co]              = sum_{n,z,y,x} g[n,co,z,y,x]
// (terms outside g or x are zero). Only dx_strided and dw_general read the
// stride; the other entry points are for stride 1, and the launcher picks
// these two whenever a stride is not 1. No float atomics anywhere: dw and db are
// reduced in two passes, per-chunk partial sums then a fixed-order sum over the
// chunks, so the result is the same on every run.
//
// Parameters of the conv3d backward kernels (conv3d_backward_mask, _dx, _dw,
// conv3d_backward_dw_volumes): one layout for every entry point.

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
    // Stride per axis (dx_strided, dw_general).
    sd: u32, sh: u32, sw: u32,
    _pad: u32,
}
