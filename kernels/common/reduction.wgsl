// Reductions over one workgroup through a tree in workgroup memory
// (layernorm_rows, softmax_rows, grad_clip's sums of squares).
// common/reduction_subgroup.wgsl has the same interface with subgroup
// operations, so a row body written against RowIds, workgroup_sum and
// workgroup_max serves both. The including kernel declares
// `override WG: u32`, a power of two; every invocation calls the reductions
// in uniform control flow, and their trailing barrier lets the caller reuse
// `tree` right away.

struct RowIds {
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
}

// The row this workgroup reduces (grids past 65535 rows spill into y).
fn workgroup_row(ids: RowIds) -> u32 {
    return ids.wid.x + ids.wid.y * ids.nwg.x;
}

var<workgroup> tree: array<f32, WG>;

fn workgroup_sum(v: f32, ids: RowIds) -> f32 {
    let t = ids.lid.x;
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

fn workgroup_max(v: f32, ids: RowIds) -> f32 {
    let t = ids.lid.x;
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
