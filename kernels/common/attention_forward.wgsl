// Parameters, bindings and the row epilogue of the attention forward kernels
// (attention, attention_subgroup).

//! include common/attention_rows.wgsl

struct Params {
    // batch * heads
    bh: u32,
    // query and key rows per slice
    tq: u32, tk: u32,
    // workgroups per (batch, head): ceil(tq / WG)
    tiles: u32,
    scale: f32,
    // whether a mask is bound, and how many consecutive slices share one
    // [tq, tk] mask matrix
    has_mask: u32, mask_div: u32,
    // head dims of q/k and of v/out (at most 4 * MAX_D4 = 512), then in vec4s
    d: u32, dv: u32, d4: u32, dv4: u32,
    // tiled: keys per workgroup-memory tile (a multiple of 4)
    tile_keys: u32,
}

// The largest finite f32, written exactly: the decimal 3.4028235e38 lies
// just above it, and a browser's compiler rejects it as out of range.
const FLT_MAX: f32 = 0x1.fffffep+127f;

// The bits of +inf, read at run time: an infinite constant expression is an
// error in WGSL, and a browser's compiler enforces it.
var<private> POS_INF_BITS: u32 = 0x7f800000u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read_write> lse: array<f32>;
// A one-element dummy when has_mask = 0.
@group(0) @binding(6) var<storage, read> mask: array<f32>;

// The scaled query row and the output accumulator of this invocation.
var<private> qs: array<vec4<f32>, MAX_D4>;
var<private> acc: array<vec4<f32>, MAX_D4>;

// Elements e..e+3 of out, those of the row's `left` remaining ones
// (unconditional stores when aligned: llvmpipe runs the bounded loop as
// per-element branches, ~20% of the kernel at d = 512).
fn store_out(e: u32, a: vec4<f32>, left: u32) {
    if ALIGNED {
        out[e] = a.x;
        out[e + 1u] = a.y;
        out[e + 2u] = a.z;
        out[e + 3u] = a.w;
        return;
    }
    for (var c = 0u; c < min(left, 4u); c++) {
        out[e + c] = a[c];
    }
}

// Writes output row o = acc / l and lse = m + log(l) from the online
// softmax's final max m_row and sum l_row. l == 0: every score was -inf
// (out = 0, lse = +inf).
fn finish_row(o: u32, m_row: f32, l_row: f32) {
    let dead = l_row == 0.0;
    let inv = select(1.0 / l_row, 0.0, dead);
    lse[o] = select(m_row + log(l_row), bitcast<f32>(POS_INF_BITS), dead);
    for (var i = 0u; i < ndv4(); i++) {
        store_out(o * p.dv + 4u * i, acc[i] * inv, p.dv - 4u * i);
    }
}
