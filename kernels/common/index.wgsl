// Thread indexing shared by the 1-D kernels.
//
// The including kernel declares `override WG: u32` (its workgroup size, a
// pipeline-overridable constant) and gives every entry point that calls
// flat_id `@workgroup_size(WG)`, so the size is stated once per kernel.

// Entry-point builtins of a 1-D kernel over a 2-D grid of workgroups.
struct FlatIds {
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
}

// Flat invocation index: grids wider than 65535 workgroups spill into y (see
// `grid_1d` on the host).
fn flat_id(ids: FlatIds) -> u32 {
    return (ids.wid.x + ids.wid.y * ids.nwg.x) * WG + ids.lid.x;
}
