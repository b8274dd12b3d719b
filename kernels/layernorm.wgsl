// Layer norm over the last axis of a [rows, n] tensor, as PyTorch's
// layer_norm with normalized_shape = [n]: biased variance,
//   y = (x - mean) * rstd * weight + bias,   rstd = 1 / sqrt(var + eps),
// with weight and bias optional. mean and rstd ([rows]) are written too:
// they are what the backward needs.
//
// Accuracy when |mean| >> std: the row is summed relative to its first
// element (shift), and x - mean is evaluated as (x - shift) - offset, which
// is exact up to the small offset's rounding (x - f32(mean) would not be).
// The variance is a second pass over the centred row, not E[x^2] - mean^2.
//
// v1 `layernorm_lanes`: one invocation per row, three passes (mean,
//   variance, write). No barriers: lavapipe's shape with many rows.
// v1b `layernorm_lanes_vec4`: v1 on vec4s for n % 4 == 0 (llvmpipe
//   scalarises per-lane loads; vec4s quarter their count).
// v2 `layernorm_rows`: one workgroup per row, strided slices and two tree
//   sums in workgroup memory.
// (v3 in layernorm_v3_subgroup.wgsl does the v2 sums with subgroups.)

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

@compute @workgroup_size(WG)
fn layernorm_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let inv_n = 1.0 / f32(p.n);
    let shift = x[base];
    var s = 0.0;
    for (var i = 0u; i < p.n; i++) {
        s += x[base + i] - shift;
    }
    let offset = s * inv_n;
    let mean = shift + offset;
    var q = 0.0;
    for (var i = 0u; i < p.n; i++) {
        let d = (x[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(q * inv_n + p.eps);
    for (var i = 0u; i < p.n; i++) {
        y[base + i] = affine(((x[base + i] - shift) - offset) * rstd, i);
    }
    mean_out[row] = mean;
    rstd_out[row] = rstd;
}

// The same buffers seen as vec4s (each entry point uses one view only).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> weight4: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> bias4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn layernorm_lanes_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if row >= p.rows {
        return;
    }
    let n4 = p.n / 4u;
    let base = row * n4;
    let inv_n = 1.0 / f32(p.n);
    let shift = x4[base].x;
    var s = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        s += x4[base + i] - shift;
    }
    let offset = ((s.x + s.y) + (s.z + s.w)) * inv_n;
    let mean = shift + offset;
    var q = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        let d = (x4[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(((q.x + q.y) + (q.z + q.w)) * inv_n + p.eps);
    for (var i = 0u; i < n4; i++) {
        var v = ((x4[base + i] - shift) - offset) * rstd;
        if p.has_weight != 0u {
            v *= weight4[i];
        }
        if p.has_bias != 0u {
            v += bias4[i];
        }
        y4[base + i] = v;
    }
    mean_out[row] = mean;
    rstd_out[row] = rstd;
}

var<workgroup> tree: array<f32, WG>;

// Tree sum over the workgroup; called in uniform control flow. The trailing
// barrier lets the caller reuse `tree` right away.
fn workgroup_sum(v: f32, t: u32) -> f32 {
    tree[t] = v;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if t < stride {
            tree[t] += tree[t + stride];
        }
        workgroupBarrier();
    }
    let r = tree[0];
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(WG)
fn layernorm_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let t = lid.x;
    let inv_n = 1.0 / f32(p.n);
    let shift = x[base];
    var s = 0.0;
    for (var i = t; i < p.n; i += WG) {
        s += x[base + i] - shift;
    }
    let offset = workgroup_sum(s, t) * inv_n;
    let mean = shift + offset;
    var q = 0.0;
    for (var i = t; i < p.n; i += WG) {
        let d = (x[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(workgroup_sum(q, t) * inv_n + p.eps);
    for (var i = t; i < p.n; i += WG) {
        y[base + i] = affine(((x[base + i] - shift) - offset) * rstd, i);
    }
    if t == 0u {
        mean_out[row] = mean;
        rstd_out[row] = rstd;
    }
}
