// The body of the one-workgroup-per-row softmax, shared by rows (softmax_rows,
// tree reductions) and subgroup (softmax_rows_subgroup, subgroup reductions): the
// kernel picks the reduction by including common/reduction.wgsl or
// common/reduction_subgroup.wgsl alongside this module. Strided slices, a
// workgroup max, then a workgroup sum of exp(x - max).

//! include common/softmax_bindings.wgsl

fn softmax_row(g: RowGroup, l: RowLane) {
    let row = workgroup_row(g);
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let t = l.lid.x;
    // Element 0 seeds every partial max, so empty slices (t >= n) are neutral.
    var m = x[base];
    for (var i = t; i < p.n; i += WG) {
        m = max(m, x[base + i]);
    }
    m = workgroup_max(m, g, l);
    var s = 0.0;
    for (var i = t; i < p.n; i += WG) {
        s += exp(x[base + i] - m);
    }
    s = workgroup_sum(s, g, l);
    write_row(base, t, WG, m, s);
}
