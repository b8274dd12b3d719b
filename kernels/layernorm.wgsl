// Layer norm over the last axis of a [rows, n] tensor, as PyTorch's
// layer_norm with normalized_shape = [n]: biased variance,
//   y = (x - mean) * rstd * weight + bias,   rstd = 1 / sqrt(var + eps),
// with weight and bias optional. mean and rstd ([rows]) are written too:
// they are what the backward needs.
//
// Accuracy when |mean| >> std: the row is summed relative to its first
// element (shift), and x - mean is evaluated as (x - shift) - offset, which
// is exact up to the small offset's rounding (x - f32(mean) would not be).
// The variance is a second pass over the centred row, not E[x^2] - mean^2.
//
// lanes `layernorm_lanes`: one invocation per row, three passes (mean,
//   variance, write). No barriers: lavapipe's shape with many rows.
// lanes `layernorm_lanes_vec4`: the same on vec4s for n % 4 == 0 (llvmpipe
//   scalarises per-lane loads; vec4s quarter their count).
// rows `layernorm_rows`: one workgroup per row, strided slices and two tree
//   sums in workgroup memory.
// (subgroup, in layernorm_subgroup.wgsl, does the rows sums with subgroups.)

//! include common/index.wgsl
//! include common/layernorm_bindings.wgsl
//! include common/reduction.wgsl
//! include common/layernorm_row.wgsl

@compute @workgroup_size(WG)
fn layernorm_lanes(ids: FlatIds) {
    let row = flat_id(ids);
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let inv_n = 1.0 / f32(p.n);
    let shift = x[base];
    var s = 0.0;
    for (var i = 0u; i < p.n; i++) {
        s += x[base + i] - shift;
    }
    let offset = s * inv_n;
    let mean = shift + offset;
    var q = 0.0;
    for (var i = 0u; i < p.n; i++) {
        let d = (x[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(q * inv_n + p.eps);
    for (var i = 0u; i < p.n; i++) {
        y[base + i] = affine(((x[base + i] - shift) - offset) * rstd, i);
    }
    mean_out[row] = mean;
    rstd_out[row] = rstd;
}

@compute @workgroup_size(WG)
fn layernorm_lanes_vec4(ids: FlatIds) {
    let row = flat_id(ids);
    if row >= p.rows {
        return;
    }
    let n4 = p.n / 4u;
    let base = row * n4;
    let inv_n = 1.0 / f32(p.n);
    let shift = x4[base].x;
    var s = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        s += x4[base + i] - shift;
    }
    let offset = ((s.x + s.y) + (s.z + s.w)) * inv_n;
    let mean = shift + offset;
    var q = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        let d = (x4[base + i] - shift) - offset;
        q += d * d;
    }
    let rstd = inverseSqrt(((q.x + q.y) + (q.z + q.w)) * inv_n + p.eps);
    for (var i = 0u; i < n4; i++) {
        var v = ((x4[base + i] - shift) - offset) * rstd;
        if p.has_weight != 0u {
            v *= weight4[i];
        }
        if p.has_bias != 0u {
            v += bias4[i];
        }
        y4[base + i] = v;
    }
    mean_out[row] = mean;
    rstd_out[row] = rstd;
}

@compute @workgroup_size(WG)
fn layernorm_rows(g: RowGroup, l: RowLane) {
    layernorm_row(g, l);
}
