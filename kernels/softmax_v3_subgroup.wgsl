// softmax and log_softmax over the last axis with subgroup reductions.
//
// v3 `softmax_rows_subgroup`: one workgroup per row as v2 (softmax.wgsl),
//   but the max and the sum are subgroupMax / subgroupAdd in registers plus
//   one workgroup-memory step across subgroups (one barrier pair each instead
//   of a log2(WG)-deep tree). Needs Features::SUBGROUP, any subgroup size.
// Same Params, bindings and semantics as softmax.wgsl.

struct Params {
    rows: u32,
    n: u32,
    log: u32,
    _pad: u32,
}

override WG: u32 = 64u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

// One slot per subgroup (WG slots cover any subgroup size).
var<workgroup> partial: array<f32, WG>;

// `is_max` is uniform; called in uniform control flow.
fn workgroup_reduce(v: f32, is_max: bool, sg: u32, num_sg: u32, lane: u32) -> f32 {
    var r = select(subgroupAdd(v), subgroupMax(v), is_max);
    if lane == 0u {
        partial[sg] = r;
    }
    workgroupBarrier();
    r = partial[0];
    for (var s = 1u; s < num_sg; s++) {
        r = select(r + partial[s], max(r, partial[s]), is_max);
    }
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(WG)
fn softmax_rows_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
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
    var m = x[base];
    for (var i = t; i < p.n; i += WG) {
        m = max(m, x[base + i]);
    }
    m = workgroup_reduce(m, true, sg, num_sg, lane);
    var s = 0.0;
    for (var i = t; i < p.n; i += WG) {
        s += exp(x[base + i] - m);
    }
    s = workgroup_reduce(s, false, sg, num_sg, lane);
    if p.log != 0u {
        let lse = m + log(s);
        for (var i = t; i < p.n; i += WG) {
            y[base + i] = x[base + i] - lse;
        }
    } else {
        let inv = 1.0 / s;
        for (var i = t; i < p.n; i += WG) {
            y[base + i] = exp(x[base + i] - m) * inv;
        }
    }
}
