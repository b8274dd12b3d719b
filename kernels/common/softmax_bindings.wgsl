// Parameters, workgroup size and bindings shared by the softmax forward
// kernels (softmax, softmax_subgroup), and the row write-out.

struct Params {
    rows: u32,
    n: u32,
    // non-zero: log_softmax
    log: u32,
    _pad: u32,
}

override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

// The same buffers seen as vec4s (each entry point uses one view only).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;

// Writes y = softmax or log_softmax of the row at `base`, given its max m and
// s = sum exp(x - m): elements first, first + stride, ...
fn write_row(base: u32, first: u32, stride: u32, m: f32, s: f32) {
    if p.log != 0u {
        let lse = m + log(s);
        for (var i = first; i < p.n; i += stride) {
            y[base + i] = x[base + i] - lse;
        }
    } else {
        let inv = 1.0 / s;
        for (var i = first; i < p.n; i += stride) {
            y[base + i] = exp(x[base + i] - m) * inv;
        }
    }
}
