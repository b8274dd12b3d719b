// softmax and log_softmax over the last axis of a [rows, n] tensor.
// Numerically stable: every row is shifted by its maximum before exp, so no
// exp overflows and log_softmax = x - (max + log(sum exp(x - max))).
// A row whose entries are all -inf gives NaN, as in PyTorch.
//
// v1 `softmax_lanes`: one invocation per row, three passes over it (max, sum
//   of exp, write). No barriers: the right shape for lavapipe whenever there
//   are enough rows to fill its lanes, and for short rows on GPUs.
// v1b `softmax_lanes_vec4`: v1 reading and writing vec4s, for n % 4 == 0.
//   llvmpipe turns every per-lane load into a scalar loop, so a quarter of
//   the load instructions is 2.5x faster there ([4096, 512]: 3.3 vs 8.4 ms).
// v2 `softmax_rows`: one workgroup per row; each invocation handles a strided
//   slice and the max and the sum go through a tree in workgroup memory.
// (v3 in softmax_v3_subgroup.wgsl does the v2 reductions with subgroups.)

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

@compute @workgroup_size(WG)
fn softmax_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    var m = x[base];
    for (var i = 1u; i < p.n; i++) {
        m = max(m, x[base + i]);
    }
    var s = 0.0;
    for (var i = 0u; i < p.n; i++) {
        s += exp(x[base + i] - m);
    }
    if p.log != 0u {
        let lse = m + log(s);
        for (var i = 0u; i < p.n; i++) {
            y[base + i] = x[base + i] - lse;
        }
    } else {
        let inv = 1.0 / s;
        for (var i = 0u; i < p.n; i++) {
            y[base + i] = exp(x[base + i] - m) * inv;
        }
    }
}

// The same buffers seen as vec4s (each entry point uses one view only).
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn softmax_lanes_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                      @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if row >= p.rows {
        return;
    }
    let n4 = p.n / 4u;
    let base = row * n4;
    var m4 = x4[base];
    for (var i = 1u; i < n4; i++) {
        m4 = max(m4, x4[base + i]);
    }
    let m = max(max(m4.x, m4.y), max(m4.z, m4.w));
    var s4 = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        s4 += exp(x4[base + i] - m);
    }
    let s = s4.x + s4.y + s4.z + s4.w;
    if p.log != 0u {
        let lse = m + log(s);
        for (var i = 0u; i < n4; i++) {
            y4[base + i] = x4[base + i] - lse;
        }
    } else {
        let inv = 1.0 / s;
        for (var i = 0u; i < n4; i++) {
            y4[base + i] = exp(x4[base + i] - m) * inv;
        }
    }
}

var<workgroup> tree: array<f32, WG>;

// Tree reductions over the workgroup; called in uniform control flow. The
// trailing barrier lets the caller reuse `tree` right away.
fn workgroup_max(v: f32, t: u32) -> f32 {
    tree[t] = v;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if t < stride {
            tree[t] = max(tree[t], tree[t + stride]);
        }
        workgroupBarrier();
    }
    let r = tree[0];
    workgroupBarrier();
    return r;
}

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
fn softmax_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let t = lid.x;
    // Element 0 seeds every partial max, so empty slices (t >= n) are neutral.
    var m = x[base];
    for (var i = t; i < p.n; i += WG) {
        m = max(m, x[base + i]);
    }
    m = workgroup_max(m, t);
    var s = 0.0;
    for (var i = t; i < p.n; i += WG) {
        s += exp(x[base + i] - m);
    }
    s = workgroup_sum(s, t);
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
