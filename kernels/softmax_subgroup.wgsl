// softmax and log_softmax over the last axis with subgroup reductions.
//
// `softmax_rows_subgroup` (vs rows, softmax.wgsl): one workgroup per row,
//   but the max and the sum are subgroupMax / subgroupAdd in registers plus
//   one workgroup-memory step across subgroups (one barrier pair each instead
//   of a log2(WG)-deep tree). Needs Features::SUBGROUP, any subgroup size.
// Same Params, bindings and semantics as softmax.wgsl.

//! include common/softmax_bindings.wgsl
//! include common/reduction_subgroup.wgsl
//! include common/softmax_row.wgsl

@compute @workgroup_size(WG)
fn softmax_rows_subgroup(g: RowGroup, l: RowLane) {
    softmax_row(g, l);
}
