// Reductions over the innermost axis with subgroup operations.
//
// `reduce_rows_subgroup` (vs rows, reduce.wgsl): one workgroup per row, but
//   each subgroup combines its partials with subgroupAdd / subgroupMax in
//   registers, and only one workgroup-memory step (a single barrier) joins
//   the subgroups. Needs Features::SUBGROUP; the subgroup size can be
//   anything the adapter uses (lavapipe 8, NVIDIA 32, AMD 32/64).
// Same Params, bindings and semantics as reduce.wgsl (ties keep the lower
// index; NaN unspecified).

//! include common/reduce_bindings.wgsl
//! include common/reduction_subgroup.wgsl

// One slot per subgroup; WG slots cover even a subgroup size of 1.
var<workgroup> part_value: array<f32, WG>;
var<workgroup> part_index: array<u32, WG>;

@compute @workgroup_size(WG)
fn reduce_rows_subgroup(g: RowGroup, l: RowLane) {
    let row = workgroup_row(g);
    if row >= p.outer {
        return;
    }
    let base = row * p.n;
    let is_max = p.op == OP_MAX;
    let part = slice_partial(base, l.lid.x, is_max);
    var value = part.value;
    var arg = part.arg;
    if is_max {
        let m = subgroupMax(value);
        arg = subgroupMin(select(0xffffffffu, arg, value == m));
        value = m;
    } else {
        value = subgroupAdd(value);
    }
    if l.lane == 0u {
        part_value[l.sg] = value;
        part_index[l.sg] = arg;
    }
    workgroupBarrier();
    if l.lid.x == 0u {
        var v = part_value[0];
        var a = part_index[0];
        for (var s = 1u; s < g.num_sg; s++) {
            let w = part_value[s];
            if is_max {
                let b = part_index[s];
                if w > v || (w == v && b < a) {
                    v = w;
                    a = b;
                }
            } else {
                v += w;
            }
        }
        finish(row, v, a);
    }
}
