// Global gradient-norm clipping, two kernels (see adamw.wgsl for the use).
//
// v1: `sumsq_partial`: a 256-wide tree reduction in workgroup memory, one
// partial sum of squares per workgroup, written to slot slot0 + group.
// `clip_scale`: one workgroup sums all slots (strided loop + tree) and writes
// scale = min(1, max_norm / (norm + 1e-6)) and the norm itself.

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

var<workgroup> acc: array<f32, 256>;

@compute @workgroup_size(256)
fn sumsq_partial(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let group = wid.x + wid.y * nwg.x;
    // Each invocation folds 4 elements so a group covers 1024.
    var s = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let i = group * 1024u + k * 256u + lid.x;
        if i < pp.n {
            let g = grad[i];
            s += g * g;
        }
    }
    acc[lid.x] = s;
    workgroupBarrier();
    for (var stride = 128u; stride > 0u; stride >>= 1u) {
        if lid.x < stride {
            acc[lid.x] += acc[lid.x + stride];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        partials[pp.slot0 + group] = acc[0];
    }
}

@group(0) @binding(0) var<uniform> sp: ScaleParams;
@group(0) @binding(1) var<storage, read> all_partials: array<f32>;
// [0] = scale, [1] = norm
@group(0) @binding(2) var<storage, read_write> result: array<f32>;

@compute @workgroup_size(256)
fn clip_scale(@builtin(local_invocation_id) lid: vec3<u32>) {
    var s = 0.0;
    for (var i = lid.x; i < sp.slots; i += 256u) {
        s += all_partials[i];
    }
    acc[lid.x] = s;
    workgroupBarrier();
    for (var stride = 128u; stride > 0u; stride >>= 1u) {
        if lid.x < stride {
            acc[lid.x] += acc[lid.x + stride];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        let norm = sqrt(acc[0]);
        result[0] = min(1.0, sp.max_norm / (norm + 1e-6));
        result[1] = norm;
    }
}
