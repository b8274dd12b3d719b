// softmax and log_softmax over the last axis of a [rows, n] tensor.
// Numerically stable: every row is shifted by its maximum before exp, so no
// exp overflows and log_softmax = x - (max + log(sum exp(x - max))).
// A row whose entries are all -inf gives NaN, as in PyTorch.
//
// lanes `softmax_lanes`: one invocation per row, three passes over it (max, sum
//   of exp, write). No barriers: the right shape for lavapipe whenever there
//   are enough rows to fill its lanes, and for short rows on GPUs.
// lanes `softmax_lanes_vec4`: the same reading and writing vec4s, for n % 4 == 0.
//   llvmpipe turns every per-lane load into a scalar loop, so a quarter of
//   the load instructions is 2.5x faster there ([4096, 512]: 3.3 vs 8.4 ms).
// rows `softmax_rows`: one workgroup per row; each invocation handles a strided
//   slice and the max and the sum go through a tree in workgroup memory.
// (subgroup, in softmax_subgroup.wgsl, does the rows reductions with subgroups.)

//! include common/index.wgsl
//! include common/softmax_bindings.wgsl
//! include common/reduction.wgsl
//! include common/softmax_row.wgsl

@compute @workgroup_size(WG)
fn softmax_lanes(ids: FlatIds) {
    let row = flat_id(ids);
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    var m = x[base];
    for (var i = 1u; i < p.n; i++) {
        m = max(m, x[base + i]);
    }
    var s = 0.0;
    for (var i = 0u; i < p.n; i++) {
        s += exp(x[base + i] - m);
    }
    write_row(base, 0u, 1u, m, s);
}

@compute @workgroup_size(WG)
fn softmax_lanes_vec4(ids: FlatIds) {
    let row = flat_id(ids);
    if row >= p.rows {
        return;
    }
    let n4 = p.n / 4u;
    let base = row * n4;
    var m4 = x4[base];
    for (var i = 1u; i < n4; i++) {
        m4 = max(m4, x4[base + i]);
    }
    let m = max(max(m4.x, m4.y), max(m4.z, m4.w));
    var s4 = vec4<f32>(0.0);
    for (var i = 0u; i < n4; i++) {
        s4 += exp(x4[base + i] - m);
    }
    let s = s4.x + s4.y + s4.z + s4.w;
    if p.log != 0u {
        let lse = m + log(s);
        for (var i = 0u; i < n4; i++) {
            y4[base + i] = x4[base + i] - lse;
        }
    } else {
        let inv = 1.0 / s;
        for (var i = 0u; i < n4; i++) {
            y4[base + i] = exp(x4[base + i] - m) * inv;
        }
    }
}

@compute @workgroup_size(WG)
fn softmax_rows(g: RowGroup, l: RowLane) {
    softmax_row(g, l);
}
