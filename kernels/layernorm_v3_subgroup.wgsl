// Layer norm over the last axis with subgroup reductions.
//
// v3 `layernorm_rows_subgroup`: one workgroup per row as v2 (layernorm.wgsl),
//   but the two sums are subgroupAdd in registers plus one workgroup-memory
//   step across subgroups. Needs Features::SUBGROUP, any subgroup size.
// Same Params, bindings and semantics as layernorm.wgsl.

//! include common/layernorm_bindings.wgsl
//! include common/reduction_subgroup.wgsl
//! include common/layernorm_row.wgsl

@compute @workgroup_size(WG)
fn layernorm_rows_subgroup(g: RowGroup, l: RowLane) {
    layernorm_row(g, l);
}
