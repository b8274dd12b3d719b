// Reductions over the innermost axis with subgroup operations.
//
// v3 `reduce_rows_subgroup`: one workgroup per row as v2 (reduce.wgsl), but
//   each subgroup combines its partials with subgroupAdd / subgroupMax in
//   registers, and only one workgroup-memory step (a single barrier) joins
//   the subgroups. Needs Features::SUBGROUP; the subgroup size can be
//   anything the adapter uses (lavapipe 8, NVIDIA 32, AMD 32/64).
// Same Params, bindings and semantics as reduce.wgsl (ties keep the lower
// index; NaN unspecified).

struct Params {
    outer: u32,
    n: u32,
    inner: u32,
    op: u32,
    write_index: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const OP_MEAN: u32 = 1u;
const OP_MAX: u32 = 2u;

override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<storage, read_write> index: array<u32>;

// One slot per subgroup; WG slots cover even a subgroup size of 1.
var<workgroup> part_value: array<f32, WG>;
var<workgroup> part_index: array<u32, WG>;

@compute @workgroup_size(WG)
fn reduce_rows_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(subgroup_id) sg: u32,
                        @builtin(num_subgroups) num_sg: u32,
                        @builtin(subgroup_invocation_id) lane: u32) {
    let row = wid.x + wid.y * nwg.x;
    if row >= p.outer {
        return;
    }
    let base = row * p.n;
    let is_max = p.op == OP_MAX;
    // Max partials start from element 0 (see reduce.wgsl v2).
    var value = 0.0;
    var arg = 0u;
    if is_max {
        value = x[base];
    }
    for (var i = lid.x; i < p.n; i += WG) {
        let v = x[base + i];
        if is_max {
            if v > value {
                value = v;
                arg = i;
            }
        } else {
            value += v;
        }
    }
    if is_max {
        let m = subgroupMax(value);
        arg = subgroupMin(select(0xffffffffu, arg, value == m));
        value = m;
    } else {
        value = subgroupAdd(value);
    }
    if lane == 0u {
        part_value[sg] = value;
        part_index[sg] = arg;
    }
    workgroupBarrier();
    if lid.x == 0u {
        var v = part_value[0];
        var a = part_index[0];
        for (var s = 1u; s < num_sg; s++) {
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
        if p.op == OP_MEAN {
            out[row] = v / f32(p.n);
        } else {
            out[row] = v;
        }
        if is_max && p.write_index != 0u {
            index[row] = a;
        }
    }
}
