// Parameters of the conv3d forward kernels (conv3d, conv3d_aligned,
// conv3d_column): one layout, so the launcher fills it once for any variant.

struct Params {
    n: u32,
    cin: u32,
    cout: u32,
    n_cob: u32,
    // Input volume, zero padding on all sides, kernel extent.
    d: u32, h: u32, w: u32,
    pad: u32,
    kd: u32, kh: u32, kw: u32,
    // bit 0: add bias, bit 1: ReLU.
    flags: u32,
    // Output volume.
    od: u32, oh: u32, ow: u32,
    // Number of 4-wide blocks along the output x axis.
    n_xb: u32,
    // Stride per axis (conv3d_strided; 1 for every other entry point).
    sd: u32, sh: u32, sw: u32,
    _pad: u32,
}
