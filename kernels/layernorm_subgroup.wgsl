// Layer norm over the last axis with subgroup reductions.
//
// `layernorm_rows_subgroup` (vs rows, layernorm.wgsl): one workgroup per row,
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
