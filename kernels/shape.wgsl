// Shape ops: strided copies (slice, permute/transpose, repeat, concat) and
// gather (index_select / embedding / take along an axis).
//
// Data is bound as raw 32-bit words (array<u32>), so one pipeline serves f32
// and u32 tensors alike: nothing here does arithmetic on the values, and a
// bit copy keeps NaN payloads intact.
//
// v1 `strided_copy`: one invocation per element of a copy domain of up to 8
// axes. The launcher describes every op as "walk this domain; read at
// in_base + sum((c % in_mod) * in_stride), write at out_base + sum(c *
// out_stride)": permute permutes the input strides, slice offsets in_base,
// repeat wraps coordinates with in_mod, concat writes each input into its
// window of the output via out_base/out_stride. The launcher first merges axes
// that are contiguous in both tensors, so most copies run with rank 1..3.
// v1 `strided_copy4`: the same walk over 4-word vectors, chosen when the
// innermost merged axis is contiguous on both sides, a multiple of 4 long and
// every base and stride is a multiple of 4 (slices of rows, permutes that keep
// the last axis, concat of rows): a quarter of the invocations and address
// arithmetic, 16-byte loads and stores.
// v2 `strided_copy_grid` / `strided_copy4_grid` (vs v1's flat walk): plans of
// exactly 3 axes (the launcher pads shorter ones with unit axes in front)
// walked by a 3-D grid of 64-wide rows, x along the innermost axis, so no
// element divides its index by the axis sizes. On llvmpipe a vector integer
// division is 8 scalar ones, and the flat walk does two per axis. Every
// parameter is read at a constant index (llvmpipe loads those once per
// vector, and an index it cannot prove uniform once per lane). A repeat's
// wrap costs a modulus per axis, skipped by a uniform branch when no axis
// wraps. The launcher takes it where the innermost axis fills at least a
// quarter of a workgroup. Tried and not kept (interleaved, one sitting):
// 8 x 8 workgroups, to fill llvmpipe's vectors with rows of 8 (permute
// [32, 512, 30] 2.0 ms against 1.7); the 4-axis form below for every plan,
// with its division, also for plans of 3 axes (2.4-2.8 ms).
// v2 `strided_copy_grid4` / `strided_copy4_grid4`: the same for plans of
// exactly 4 axes (attention's head split [B, T, H, d] -> [B, H, T, d] is one),
// z along axis 0, y along axis 1 and x along axes 2 and 3 together, split by
// one division per element: rows of d alone would leave most of a workgroup
// idle, and the flat walk would divide four times.
// v1 `gather`: out[o, k, i] = x[o, idx[k], i] for x viewed as [outer, axis,
// inner]. Indices are clamped to axis-1 on the device (the launcher checks
// them on the host whenever they come from the host).
// v1 `gather_elements` (torch.gather): out[c] = x[c with c[axis] = idx[c]],
// out and idx of one shape (idx's), x's strides applied to idx's coordinate;
// the same clamping.

//! include common/index.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 256u;

struct Params {
    n: u32,
    rank: u32,
    in_base: u32,
    out_base: u32,
    // Domain shape, input coordinate modulus, input strides and output
    // strides, innermost axis last, padded to 8 axes.
    dims: array<vec4<u32>, 2>,
    in_mod: array<vec4<u32>, 2>,
    in_strides: array<vec4<u32>, 2>,
    out_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;

// The vec4 view of the same buffers, used only by `strided_copy4`.
@group(0) @binding(1) var<storage, read> src4: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> dst4: array<vec4<u32>>;

fn axis(v: array<vec4<u32>, 2>, i: u32) -> u32 {
    return v[i / 4u][i % 4u];
}

// (input offset, output offset) of domain element i.
fn offsets(i: u32) -> vec2<u32> {
    var rem = i;
    var off = vec2<u32>(p.in_base, p.out_base);
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let k = u32(d);
        let size = axis(p.dims, k);
        let c = rem % size;
        rem = rem / size;
        off.x += (c % axis(p.in_mod, k)) * axis(p.in_strides, k);
        off.y += c * axis(p.out_strides, k);
    }
    return off;
}

@compute @workgroup_size(WG)
fn strided_copy(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let off = offsets(i);
    dst[off.y] = src[off.x];
}

@compute @workgroup_size(WG)
fn strided_copy4(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let off = offsets(i);
    dst4[off.y] = src4[off.x];
}

// (input offset, output offset) of the element at grid position g: x on the
// innermost axis (dims[0].z), y on the middle one, z on the outer one.
fn grid_offsets(g: vec3<u32>) -> vec2<u32> {
    let c = vec3<u32>(g.z, g.y, g.x);
    let m = p.in_mod[0].xyz;
    var ci = c;
    if any(m != p.dims[0].xyz) {
        ci = c % m;
    }
    return vec2<u32>(p.in_base + dot(ci, p.in_strides[0].xyz),
                     p.out_base + dot(c, p.out_strides[0].xyz));
}

@compute @workgroup_size(64)
fn strided_copy_grid(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= p.dims[0].z {
        return;
    }
    let off = grid_offsets(g);
    dst[off.y] = src[off.x];
}

@compute @workgroup_size(64)
fn strided_copy4_grid(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= p.dims[0].z {
        return;
    }
    let off = grid_offsets(g);
    dst4[off.y] = src4[off.x];
}

// (input offset, output offset) of the element at grid position g of a
// 4-axis plan: x spans axes 2 and 3 (dims[0].z * dims[0].w elements).
fn grid4_offsets(g: vec3<u32>) -> vec2<u32> {
    let dims = p.dims[0];
    let c = vec4<u32>(g.z, g.y, g.x / dims.w, g.x % dims.w);
    let m = p.in_mod[0];
    var ci = c;
    if any(m != dims) {
        ci = c % m;
    }
    return vec2<u32>(p.in_base + dot(ci, p.in_strides[0]), p.out_base + dot(c, p.out_strides[0]));
}

@compute @workgroup_size(64)
fn strided_copy_grid4(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= p.dims[0].z * p.dims[0].w {
        return;
    }
    let off = grid4_offsets(g);
    dst[off.y] = src[off.x];
}

@compute @workgroup_size(64)
fn strided_copy4_grid4(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= p.dims[0].z * p.dims[0].w {
        return;
    }
    let off = grid4_offsets(g);
    dst4[off.y] = src4[off.x];
}

struct GatherParams {
    n: u32,
    // Number of indices, size of the gathered axis, product of the axes after it.
    k: u32,
    axis_len: u32,
    inner: u32,
}

@group(0) @binding(0) var<uniform> gp: GatherParams;
@group(0) @binding(3) var<storage, read> indices: array<u32>;

@compute @workgroup_size(WG)
fn gather(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= gp.n {
        return;
    }
    let inner_i = i % gp.inner;
    let rest = i / gp.inner;
    let k = rest % gp.k;
    let outer = rest / gp.k;
    let row = min(indices[k], gp.axis_len - 1u);
    dst[i] = src[(outer * gp.axis_len + row) * gp.inner + inner_i];
}

struct ElementsParams {
    n: u32,
    rank: u32,
    axis: u32,
    // Size of the gathered axis of x.
    axis_len: u32,
    // Shape of the index (and output), and x's element strides, padded to 8 axes.
    idx_shape: array<vec4<u32>, 2>,
    x_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> ep: ElementsParams;

@compute @workgroup_size(WG)
fn gather_elements(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= ep.n {
        return;
    }
    var rem = i;
    var off = 0u;
    for (var d = i32(ep.rank) - 1; d >= 0; d--) {
        let k = u32(d);
        let size = axis(ep.idx_shape, k);
        let c = rem % size;
        rem = rem / size;
        if k != ep.axis {
            off += c * axis(ep.x_strides, k);
        }
    }
    let row = min(indices[i], ep.axis_len - 1u);
    dst[i] = src[off + row * axis(ep.x_strides, ep.axis)];
}
