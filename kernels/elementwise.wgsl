// Elementwise unary and broadcasting binary ops.
//
// v1: one invocation per output element, flat index over a 2D grid of
// workgroups (so tensors beyond 65535*256 elements still dispatch). The op is
// a runtime switch on a uniform: it costs one uniform branch per element and
// saves compiling ~25 pipelines on lavapipe, where each costs ~1 s cold.

//! include common/index.wgsl
//! include common/activation.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 256u;

struct Params {
    n: u32,
    rank: u32,
    op: u32,
    alpha: f32,
    // Output shape and the element strides of a and b (0 on broadcast axes),
    // innermost axis last, padded to 8 axes.
    shape: array<vec4<u32>, 2>,
    a_strides: array<vec4<u32>, 2>,
    b_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

@group(0) @binding(3) var<storage, read> b: array<f32>;

fn axis(v: array<vec4<u32>, 2>, i: u32) -> u32 {
    return v[i / 4u][i % 4u];
}

// log(1 + u) for u >= 0 without the rounding of 1 + u at small u: its
// series below 1/4 (13 terms, truncation < 3e-9 relative). The correction
// u / ((1 + u) - 1) would be shorter, but the shader compiler folds
// (1 + u) - 1 back to u.
fn log1p(u: f32) -> f32 {
    if u >= 0.25 {
        return log(1.0 + u);
    }
    var s = 0.0;
    for (var k = 13u; k >= 1u; k--) {
        s = 1.0 / f32(k) - u * s;
    }
    return u * s;
}

// PyTorch's softplus (beta 1, threshold 20): log(1 + e^x), x above 20.
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        return x;
    }
    return max(x, 0.0) + log1p(exp(-abs(x)));
}

fn unary_op(op: u32, x: f32, alpha: f32) -> f32 {
    switch op {
        case 0u: { return -x; }
        case 1u: { return exp(x); }
        case 2u: { return log(x); }
        case 3u: { return sqrt(x); }
        case 4u: { return inverseSqrt(x); }
        case 5u: { return abs(x); }
        case 6u: { return max(x, 0.0); }
        case 7u: { return sigmoid(x); }
        case 8u: { return tanh(clamp(x, -15.0, 15.0)); }
        case 9u: { return gelu_tanh(x); }
        case 10u: { return x * sigmoid(x); }
        case 11u: { return x * x; }
        case 12u: { return 1.0 / x; }
        case 13u: { return x + alpha; }
        case 14u: { return x * alpha; }
        case 15u: { return pow(x, alpha); }
        case 16u: { return max(x, alpha); }
        case 17u: { return min(x, alpha); }
        case 18u: { return select(0.0, 1.0, x > alpha); }
        case 19u: { return gelu_erf(x); }
        case 20u: { return softplus(x); }
        default: { return x; }
    }
}

fn binary_op(op: u32, x: f32, y: f32) -> f32 {
    switch op {
        case 0u: { return x + y; }
        case 1u: { return x - y; }
        case 2u: { return x * y; }
        case 3u: { return x / y; }
        case 4u: { return max(x, y); }
        case 5u: { return min(x, y); }
        case 6u: { return pow(x, y); }
        case 7u: { return select(0.0, 1.0, x > y); }
        default: { return x; }
    }
}

@compute @workgroup_size(WG)
fn unary(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    out[i] = unary_op(p.op, a[i], p.alpha);
}

@compute @workgroup_size(WG)
fn binary(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    // Unravel the output index and map it through both operands' strides.
    var rem = i;
    var ia = 0u;
    var ib = 0u;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let k = u32(d);
        let size = axis(p.shape, k);
        let c = rem % size;
        rem = rem / size;
        ia += c * axis(p.a_strides, k);
        ib += c * axis(p.b_strides, k);
    }
    out[i] = binary_op(p.op, a[ia], b[ib]);
}

// Index into an operand of `len` elements that is a suffix of the output
// (p.n elements): the modulo only where it is broadcast, a branch on
// uniform values.
fn suffix_index(i: u32, len: u32) -> u32 {
    if len == p.n {
        return i;
    }
    return i % len;
}

// Fast path for the common broadcasts where each operand is a suffix of the
// output shape (same shape, bias over the last axes, scalar): the operand
// index is i mod its length, no per-axis unravelling. p.shape[0] / [1] hold
// the operand lengths.
@compute @workgroup_size(WG)
fn binary_suffix(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let ia = suffix_index(i, p.shape[0].x);
    let ib = suffix_index(i, p.shape[0].y);
    out[i] = binary_op(p.op, a[ia], b[ib]);
}

// ---- vec4 (v2) ----------------------------------------------------------
//
// v2 (vs v1's one element per invocation): `unary4`, `binary_suffix4` and
// `unary_backward4` take 4 elements per invocation as vec4 loads and stores,
// where every length involved is a multiple of 4 (p.n counts vec4s). On
// llvmpipe a storage access with a per-lane address is a loop over the
// lanes, so one vec4 access costs about what one scalar access does: a
// same-shape add of [1024, 1024] went from 18 ms to 5 ms (docs/performance.md,
// change 6).
// GPUs also prefer 16-byte accesses.

@group(0) @binding(1) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> b4: array<vec4<f32>>;

fn unary4_op(op: u32, x: vec4<f32>, alpha: f32) -> vec4<f32> {
    return vec4<f32>(unary_op(op, x.x, alpha), unary_op(op, x.y, alpha),
                     unary_op(op, x.z, alpha), unary_op(op, x.w, alpha));
}

@compute @workgroup_size(WG)
fn unary4(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    out4[i] = unary4_op(p.op, a4[i], p.alpha);
}

// binary_suffix in vec4s: p.shape[0] holds the operands' lengths in vec4s.
@compute @workgroup_size(WG)
fn binary_suffix4(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let x = a4[suffix_index(i, p.shape[0].x)];
    let y = b4[suffix_index(i, p.shape[0].y)];
    out4[i] = vec4<f32>(binary_op(p.op, x.x, y.x), binary_op(p.op, x.y, y.y),
                        binary_op(p.op, x.z, y.z), binary_op(p.op, x.w, y.w));
}

// ---- 16 per invocation (v3) ---------------------------------------------
//
// v3 (vs v2's vec4): `binary_suffix16` moves 16 elements per access as a
// mat4x4, where every length is a multiple of 16 (p.n and the lengths in
// shape[0] count 16-element blocks). llvmpipe's cost per storage access is
// mostly per lane, not per byte: `elementwise/add_same_shape` [1024, 1024]
// went from 1.44 to 0.75 ms (docs/performance.md, change 11). The unary
// kernels stay at vec4: with 16 elements per invocation gelu_erf measured
// no faster and its backward slower (1.1-1.5x), their arithmetic spilling.

@group(0) @binding(1) var<storage, read> a16: array<mat4x4<f32>>;
@group(0) @binding(2) var<storage, read_write> out16: array<mat4x4<f32>>;
@group(0) @binding(3) var<storage, read> b16: array<mat4x4<f32>>;

fn binary4_op(op: u32, x: vec4<f32>, y: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(binary_op(op, x.x, y.x), binary_op(op, x.y, y.y),
                     binary_op(op, x.z, y.z), binary_op(op, x.w, y.w));
}

@compute @workgroup_size(WG)
fn binary_suffix16(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let x = a16[suffix_index(i, p.shape[0].x)];
    let y = b16[suffix_index(i, p.shape[0].y)];
    out16[i] = mat4x4<f32>(binary4_op(p.op, x[0], y[0]), binary4_op(p.op, x[1], y[1]),
                           binary4_op(p.op, x[2], y[2]), binary4_op(p.op, x[3], y[3]));
}

// ---- backward ----------------------------------------------------------
//
// `unary_backward`: gx = gy * f'(x), with f' written from x and the saved
// forward output y where that is cheaper or more stable. Reuses `a` = x,
// `out` = gx, binding 3 = gy and binding 4 = y.
//
// `sum_to_shape`: the gradient of a broadcast. Each output element (of the
// operand's own shape) sums the gradient over the positions that broadcast
// from it. `p.shape` is the operand shape padded to the broadcast rank with
// 1s, `p.a_strides` the strides of the broadcast gradient, and
// `p.b_strides` the sizes of the broadcast (reduced) axes, 1 elsewhere.

@group(0) @binding(3) var<storage, read> gy: array<f32>;
@group(0) @binding(4) var<storage, read> y: array<f32>;

fn unary_derivative(op: u32, x: f32, yv: f32, alpha: f32) -> f32 {
    switch op {
        case 0u: { return -1.0; }
        case 1u: { return yv; }
        case 2u: { return 1.0 / x; }
        case 3u: { return 0.5 / yv; }
        case 4u: { return -0.5 * yv * yv * yv; }
        case 5u: { return sign(x); }
        case 6u: { return select(0.0, 1.0, x > 0.0); }
        case 7u: { return yv * (1.0 - yv); }
        case 8u: { return 1.0 - yv * yv; }
        case 9u: { return gelu_tanh_grad(x); }
        case 10u: {
            let s = sigmoid(x);
            return s * (1.0 + x * (1.0 - s));
        }
        case 11u: { return 2.0 * x; }
        case 12u: { return -yv * yv; }
        case 13u: { return 1.0; }
        case 14u: { return alpha; }
        case 15u: { return alpha * pow(x, alpha - 1.0); }
        case 16u: { return select(0.0, 1.0, x >= alpha); }
        case 17u: { return select(0.0, 1.0, x <= alpha); }
        case 19u: { return gelu_erf_grad(x); }
        case 20u: { return select(sigmoid(x), 1.0, x > 20.0); }
        default: { return 0.0; }
    }
}

@compute @workgroup_size(WG)
fn unary_backward(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    out[i] = gy[i] * unary_derivative(p.op, a[i], y[i], p.alpha);
}

@group(0) @binding(3) var<storage, read> gy4: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> y4: array<vec4<f32>>;

// unary_backward in vec4s (see the vec4 section above).
@compute @workgroup_size(WG)
fn unary_backward4(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let x = a4[i];
    let yv = y4[i];
    let d = vec4<f32>(unary_derivative(p.op, x.x, yv.x, p.alpha),
                      unary_derivative(p.op, x.y, yv.y, p.alpha),
                      unary_derivative(p.op, x.z, yv.z, p.alpha),
                      unary_derivative(p.op, x.w, yv.w, p.alpha));
    out4[i] = gy4[i] * d;
}

@compute @workgroup_size(WG)
fn sum_to_shape(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    // Offset of this element in the broadcast gradient (at index 0 of every
    // reduced axis), and the number of positions that fold onto it.
    var rem = i;
    var base = 0u;
    var count = 1u;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let k = u32(d);
        let size = axis(p.shape, k);
        base += (rem % size) * axis(p.a_strides, k);
        rem = rem / size;
        count *= axis(p.b_strides, k);
    }
    var s = 0.0;
    for (var r = 0u; r < count; r++) {
        var q = r;
        var off = base;
        for (var d = i32(p.rank) - 1; d >= 0; d--) {
            let k = u32(d);
            let red = axis(p.b_strides, k);
            off += (q % red) * axis(p.a_strides, k);
            q = q / red;
        }
        s += a[off];
    }
    out[i] = s;
}

// v2 `sum_rows` / `sum_rows4` (vs sum_to_shape, one invocation per output
// that decodes every summed position through the rank's divisions): the
// common case of a broadcast gradient, an operand broadcast along leading
// axes only (a bias [N] against [.., N]). The gradient is viewed as
// [rows, n] = p.shape[0], p.shape[1] and summed over rows, one output (or
// one vec4 of outputs) per invocation, rows in order as sum_to_shape sums
// them, so the result has the same bits. Workgroups of 8 lanes: a bias of
// 128 outputs is 32 vec4 lanes, which must still spread over the cores.
@compute @workgroup_size(8)
fn sum_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 8u + lid;
    let n = axis(p.shape, 1u);
    if i >= n {
        return;
    }
    var s = 0.0;
    for (var r = 0u; r < axis(p.shape, 0u); r++) {
        s += a[r * n + i];
    }
    out[i] = s;
}

@compute @workgroup_size(8)
fn sum_rows4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 8u + lid;
    let n4 = axis(p.shape, 1u) / 4u;
    if i >= n4 {
        return;
    }
    var s = vec4<f32>(0.0);
    for (var r = 0u; r < axis(p.shape, 0u); r++) {
        s += a4[r * n4 + i];
    }
    out4[i] = s;
}
