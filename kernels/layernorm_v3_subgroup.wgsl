// Layer norm over the last axis with subgroup reductions.
//
// v3 `layernorm_rows_subgroup`: one workgroup per row as v2 (layernorm.wgsl),
//   but the two sums are subgroupAdd in registers plus one workgroup-memory
//   step across subgroups. Needs Features::SUBGROUP, any subgroup size.
// Same Params, bindings and semantics as layernorm.wgsl.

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
@group(0) @binding(5) var<storage, read> weight: array<f32>;
@group(0) @binding(6) var<storage, read> bias: array<f32>;

// One slot per subgroup (WG slots cover any subgroup size).
var<workgroup> partial: array<f32, WG>;

// Called in uniform control flow.
fn workgroup_sum(v: f32, sg: u32, num_sg: u32, lane: u32) -> f32 {
    let r = subgroupAdd(v);
    if lane == 0u {
        partial[sg] = r;
    }
    workgroupBarrier();
    var total = partial[0];
    for (var s = 1u; s < num_sg; s++) {
        total += partial[s];
    }
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(WG)
fn layernorm_rows_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                           @builtin(local_invocation_id) lid: vec3<u32>,
                           @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(subgroup_id) sg: u32,
                           @builtin(num_subgroups) num_sg: u32,
                           @builtin(subgroup_invocation_id) lane: u32) {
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
    let offset = workgroup_sum(s, sg, num_sg, lane) * inv_n;
    let mean = shift + offset;
    var q = 0.0;
    for (var i = t; i < p.n; i += WG) {
        let d = (x[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(workgroup_sum(q, sg, num_sg, lane) * inv_n + p.eps);
    for (var i = t; i < p.n; i += WG) {
        var v = ((x[base + i] - shift) - offset) * rstd;
        if p.has_weight != 0u {
            v *= weight[i];
        }
        if p.has_bias != 0u {
            v += bias[i];
        }
        y[base + i] = v;
    }
    if t == 0u {
        mean_out[row] = mean;
        rstd_out[row] = rstd;
    }
}
