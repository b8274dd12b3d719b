// Parameters, workgroup size and bindings shared by the layer-norm forward
// kernels (layernorm, layernorm_subgroup), and the optional affine step.

struct Params {
    rows: u32,
    n: u32,
    has_weight: u32,
    has_bias: u32,
    eps: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> mean_out: array<f32>;
@group(0) @binding(4) var<storage, read_write> rstd_out: array<f32>;
// One-element dummies when absent (has_weight / has_bias = 0).
@group(0) @binding(5) var<storage, read> weight: array<f32>;
@group(0) @binding(6) var<storage, read> bias: array<f32>;

// The same buffers seen as vec4s (each entry point uses one view only).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> weight4: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> bias4: array<vec4<f32>>;

// v * weight[i] + bias[i], each where present.
fn affine(v: f32, i: u32) -> f32 {
    var r = v;
    if p.has_weight != 0u {
        r *= weight[i];
    }
    if p.has_bias != 0u {
        r += bias[i];
    }
    return r;
}
