// What the 3x3 row kernels of conv3d's backward share (conv3d_backward_dx.wgsl's
// dx_rows3x3_*, conv3d_backward_dw.wgsl's dw_rows3x3): the aligned input
// window of a 4-wide output block, as conv3d_aligned.wgsl reads it.

override PAD: u32 = 1u;
// The input window of x block xb starts at x = 4*xb - PAD, element OFF of
// chunk xb - PADC; its 6 elements (4 outputs, 3 taps) span NC chunks.
override PADC: u32 = (PAD + 3u) / 4u;
override OFF: u32 = 4u * PADC - PAD;
override NC: u32 = (OFF + 5u) / 4u + 1u;

// The NC vec4 chunks of one row around a block.
alias Row = array<vec4<f32>, 3>;

// Element e of the concatenated chunks (e is a constant once inlined).
fn pick(r: Row, e: u32) -> f32 {
    return r[e / 4u][e % 4u];
}

// Input x at the 4 outputs' positions for tap kx.
fn window(r: Row, kx: u32) -> vec4<f32> {
    let s = OFF + kx;
    return vec4<f32>(pick(r, s), pick(r, s + 1u), pick(r, s + 2u), pick(r, s + 3u));
}
