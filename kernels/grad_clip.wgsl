// Global gradient-norm clipping, two kernels (see adamw.wgsl for the use).
//
// v1: `sumsq_partial`: a 256-wide tree reduction in workgroup memory, one
// partial sum of squares per workgroup, written to slot slot0 + group.
// `clip_scale`: one workgroup sums all slots (strided loop + tree) and writes
// scale = min(1, max_norm / (norm + 1e-6)) and the norm itself.

//! include common/reduction.wgsl

// Invocations per workgroup (a power of two, for the tree).
override WG: u32 = 256u;

struct PartialParams {
    n: u32,
    slot0: u32,
}

struct ScaleParams {
    slots: u32,
    max_norm: f32,
}

@group(0) @binding(0) var<uniform> pp: PartialParams;
@group(0) @binding(1) var<storage, read> grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> partials: array<f32>;

@compute @workgroup_size(WG)
fn sumsq_partial(g: RowGroup, l: RowLane) {
    let group = workgroup_row(g);
    // Each invocation folds 4 elements so a group covers 4 WG.
    var s = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let i = group * 4u * WG + k * WG + l.lid.x;
        if i < pp.n {
            let g = grad[i];
            s += g * g;
        }
    }
    let total = workgroup_sum(s, g, l);
    if l.lid.x == 0u {
        partials[pp.slot0 + group] = total;
    }
}

@group(0) @binding(0) var<uniform> sp: ScaleParams;
@group(0) @binding(1) var<storage, read> all_partials: array<f32>;
// [0] = scale, [1] = norm
@group(0) @binding(2) var<storage, read_write> result: array<f32>;

@compute @workgroup_size(WG)
fn clip_scale(g: RowGroup, l: RowLane) {
    var s = 0.0;
    for (var i = l.lid.x; i < sp.slots; i += WG) {
        s += all_partials[i];
    }
    let total = workgroup_sum(s, g, l);
    if l.lid.x == 0u {
        let norm = sqrt(total);
        result[0] = min(1.0, sp.max_norm / (norm + 1e-6));
        result[1] = norm;
    }
}
