// Parameters, op codes, workgroup size and bindings shared by the reduction
// kernels (reduce, reduce_subgroup), with the output writer and the
// strided row partial that both one-workgroup-per-row kernels start from.

struct Params {
    outer: u32,
    n: u32,
    inner: u32,
    // 0 sum, 1 mean, 2 max
    op: u32,
    // non-zero: also write the argmax into `index` (max only)
    write_index: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const OP_SUM: u32 = 0u;
const OP_MEAN: u32 = 1u;
const OP_MAX: u32 = 2u;

// Invocations per workgroup; a power of two for reduce.wgsl's tree.
override WG: u32 = 256u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
// Always bound (a one-element dummy when no index is wanted) so that both
// entry points have the same layout.
@group(0) @binding(3) var<storage, read_write> index: array<u32>;

// Writes output o: the mean divides the sum; max also writes its index.
fn finish(o: u32, value: f32, arg: u32) {
    if p.op == OP_MEAN {
        out[o] = value / f32(p.n);
    } else {
        out[o] = value;
    }
    if p.op == OP_MAX && p.write_index != 0u {
        index[o] = arg;
    }
}

// A sum, or a max and its index.
struct Partial {
    value: f32,
    arg: u32,
}

// Strided partial of the row at `base`: invocation t takes t, t + WG, ...
// For max every partial starts from element 0, so a slice that is empty
// (t >= n) or holds nothing larger ties with index 0, which is then the
// right answer.
fn slice_partial(base: u32, t: u32, is_max: bool) -> Partial {
    var value = 0.0;
    var arg = 0u;
    if is_max {
        value = x[base];
    }
    for (var i = t; i < p.n; i += WG) {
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
    return Partial(value, arg);
}
