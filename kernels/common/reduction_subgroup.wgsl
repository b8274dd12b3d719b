// Reductions over one workgroup with subgroup operations: subgroupAdd /
// subgroupMax in registers, then one workgroup-memory step across subgroups.
// The same interface as common/reduction.wgsl (RowGroup, RowLane,
// workgroup_row, workgroup_sum, workgroup_max; why two structs: see there),
// so a row body serves both. Needs Features::SUBGROUP, any subgroup size.
// The including kernel declares `override WG: u32`; callers stay in uniform
// control flow.

// What all invocations of the workgroup share (num_subgroups is uniform).
struct RowGroup {
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(num_subgroups) num_sg: u32,
}

// What tells the invocations apart.
struct RowLane {
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(subgroup_id) sg: u32,
    @builtin(subgroup_invocation_id) lane: u32,
}

// The row this workgroup reduces (grids past 65535 rows spill into y).
fn workgroup_row(g: RowGroup) -> u32 {
    return g.wid.x + g.wid.y * g.nwg.x;
}

// One slot per subgroup (WG slots cover any subgroup size).
var<workgroup> partial: array<f32, WG>;

fn workgroup_sum(v: f32, g: RowGroup, l: RowLane) -> f32 {
    let r = subgroupAdd(v);
    if l.lane == 0u {
        partial[l.sg] = r;
    }
    workgroupBarrier();
    var total = partial[0];
    for (var s = 1u; s < g.num_sg; s++) {
        total += partial[s];
    }
    workgroupBarrier();
    return total;
}

fn workgroup_max(v: f32, g: RowGroup, l: RowLane) -> f32 {
    let r = subgroupMax(v);
    if l.lane == 0u {
        partial[l.sg] = r;
    }
    workgroupBarrier();
    var total = partial[0];
    for (var s = 1u; s < g.num_sg; s++) {
        total = max(total, partial[s]);
    }
    workgroupBarrier();
    return total;
}
