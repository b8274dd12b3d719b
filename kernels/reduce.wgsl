// Reductions over one axis: sum, mean and max (with the argmax index).
// The tensor is viewed as [outer, n, inner] and reduced over n; the output is
// [outer, inner] (row-major, so the launcher only reshapes it).
//
// lanes `reduce_lanes`: one invocation per output element, a serial loop over
//   the axis. Neighbouring invocations take neighbouring `inner` positions, so
//   loads are coalesced for strided axes. With inner == 1 every invocation
//   walks its own row: no barriers and no cross-lane traffic, which is what
//   lavapipe likes when there are enough rows to fill its SIMD lanes.
// lanes `reduce_lanes_vec4`: the same for inner == 1 and n % 4 == 0, reading vec4s
//   (llvmpipe scalarises every per-lane load; vec4s quarter their count).
// lanes `reduce_strided_vec4`: the same for inner % 4 == 0, each invocation
//   reducing four neighbouring `inner` positions as one vec4 (column sums of
//   a [rows, width] activation, e.g. a bias gradient).
// rows `reduce_rows`: one workgroup per row (inner == 1 only). Each invocation
//   reduces a strided slice of the row, then a tree in workgroup memory
//   combines the WG partials. For few, long rows, and for GPUs.
// (subgroup, in reduce_subgroup.wgsl, replaces the tree with subgroup operations.)
//
// Max keeps the first index of the maximum (ties go to the lower index, as
// PyTorch documents); NaN inputs give unspecified results.

//! include common/reduce_bindings.wgsl

@compute @workgroup_size(WG)
fn reduce_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if o >= p.outer * p.inner {
        return;
    }
    let a = o / p.inner;
    let c = o % p.inner;
    let base = a * p.n * p.inner + c;
    if p.op == OP_MAX {
        var best = x[base];
        var arg = 0u;
        for (var i = 1u; i < p.n; i++) {
            let v = x[base + i * p.inner];
            if v > best {
                best = v;
                arg = i;
            }
        }
        finish(o, best, arg);
    } else {
        // Two accumulators: shorter dependency chains and a little less
        // rounding error on long axes.
        var s0 = 0.0;
        var s1 = 0.0;
        var i = 0u;
        for (; i + 1u < p.n; i += 2u) {
            s0 += x[base + i * p.inner];
            s1 += x[base + (i + 1u) * p.inner];
        }
        if i < p.n {
            s0 += x[base + i * p.inner];
        }
        finish(o, s0 + s1, 0u);
    }
}

// x seen as vec4s, for the aligned-rows entry point only.
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn reduce_lanes_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                     @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if row >= p.outer {
        return;
    }
    let n4 = p.n / 4u;
    let base = row * n4;
    if p.op == OP_MAX {
        // Per component: the best value and the vec4 index it came from.
        var best = x4[base];
        var arg = vec4<u32>(0u);
        for (var i = 1u; i < n4; i++) {
            let v = x4[base + i];
            let better = v > best;
            best = select(best, v, better);
            arg = select(arg, vec4<u32>(i), better);
        }
        // Element index 4 * arg + component; ties go to the lower one.
        var value = best.x;
        var index = 4u * arg.x;
        for (var c = 1u; c < 4u; c++) {
            let e = 4u * arg[c] + c;
            if best[c] > value || (best[c] == value && e < index) {
                value = best[c];
                index = e;
            }
        }
        finish(row, value, index);
    } else {
        var s = vec4<f32>(0.0);
        for (var i = 0u; i < n4; i++) {
            s += x4[base + i];
        }
        finish(row, (s.x + s.y) + (s.z + s.w), 0u);
    }
}

// out and index seen as vec4s, for the strided vec4 entry point only.
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> index4: array<vec4<u32>>;

@compute @workgroup_size(WG)
fn reduce_strided_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                       @builtin(num_workgroups) nwg: vec3<u32>) {
    let inner4 = p.inner / 4u;
    let o = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if o >= p.outer * inner4 {
        return;
    }
    let a = o / inner4;
    let base = a * p.n * inner4 + o % inner4;
    if p.op == OP_MAX {
        var best = x4[base];
        var arg = vec4<u32>(0u);
        for (var i = 1u; i < p.n; i++) {
            let v = x4[base + i * inner4];
            let better = v > best;
            best = select(best, v, better);
            arg = select(arg, vec4<u32>(i), better);
        }
        out4[o] = best;
        if p.write_index != 0u {
            index4[o] = arg;
        }
    } else {
        var s = vec4<f32>(0.0);
        for (var i = 0u; i < p.n; i++) {
            s += x4[base + i * inner4];
        }
        if p.op == OP_MEAN {
            s /= f32(p.n);
        }
        out4[o] = s;
    }
}

var<workgroup> tree_value: array<f32, WG>;
var<workgroup> tree_index: array<u32, WG>;

@compute @workgroup_size(WG)
fn reduce_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    if row >= p.outer {
        return;
    }
    let base = row * p.n;
    let t = lid.x;
    let is_max = p.op == OP_MAX;
    let part = slice_partial(base, t, is_max);
    tree_value[t] = part.value;
    tree_index[t] = part.arg;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if t < stride {
            let v = tree_value[t + stride];
            if is_max {
                let i = tree_index[t + stride];
                let mine = tree_value[t];
                if v > mine || (v == mine && i < tree_index[t]) {
                    tree_value[t] = v;
                    tree_index[t] = i;
                }
            } else {
                tree_value[t] += v;
            }
        }
        workgroupBarrier();
    }
    if t == 0u {
        finish(row, tree_value[0], tree_index[0]);
    }
}
