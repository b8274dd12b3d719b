// Reductions over one workgroup through a tree in workgroup memory
// (layernorm_rows, softmax_rows, grad_clip's sums of squares).
// common/reduction_subgroup.wgsl has the same interface with subgroup
// operations, so a row body written against RowGroup, RowLane,
// workgroup_sum and workgroup_max serves both. The including kernel declares
// `override WG: u32`, a power of two; every invocation calls the reductions
// in uniform control flow, and their trailing barrier lets the caller reuse
// `tree` right away.
//
// The ids come in two structs because WGSL's uniformity analysis judges a
// struct as a whole: a row number computed from a struct that also holds
// local_invocation_id counts as non-uniform, and a browser then rejects the
// barrier after `if row >= rows { return; }` (naga does not check this).

// What all invocations of the workgroup share.
struct RowGroup {
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
}

// What tells the invocations apart.
struct RowLane {
    @builtin(local_invocation_id) lid: vec3<u32>,
}

// The row this workgroup reduces (grids past 65535 rows spill into y).
fn workgroup_row(g: RowGroup) -> u32 {
    return g.wid.x + g.wid.y * g.nwg.x;
}

var<workgroup> tree: array<f32, WG>;

fn workgroup_sum(v: f32, g: RowGroup, l: RowLane) -> f32 {
    let t = l.lid.x;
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

fn workgroup_max(v: f32, g: RowGroup, l: RowLane) -> f32 {
    let t = l.lid.x;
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
