// The body of the one-workgroup-per-row layer norm, shared by rows
// (layernorm_rows, tree sums) and subgroup (layernorm_rows_subgroup, subgroup
// sums): the kernel picks the reduction by including common/reduction.wgsl
// or common/reduction_subgroup.wgsl alongside this module. Strided slices, two
// workgroup sums (the shifted mean, then the centred variance).

//! include common/layernorm_bindings.wgsl

fn layernorm_row(g: RowGroup, l: RowLane) {
    let row = workgroup_row(g);
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let t = l.lid.x;
    let inv_n = 1.0 / f32(p.n);
    let shift = x[base];
    var s = 0.0;
    for (var i = t; i < p.n; i += WG) {
        s += x[base + i] - shift;
    }
    let offset = workgroup_sum(s, g, l) * inv_n;
    let mean = shift + offset;
    var q = 0.0;
    for (var i = t; i < p.n; i += WG) {
        let d = (x[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(workgroup_sum(q, g, l) * inv_n + p.eps);
    for (var i = t; i < p.n; i += WG) {
        y[base + i] = affine(((x[base + i] - shift) - offset) * rstd, i);
    }
    if t == 0u {
        mean_out[row] = mean;
        rstd_out[row] = rstd;
    }
}
