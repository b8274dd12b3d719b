// Backward of maxpool3d (kernel 2, stride 2, floor; maxpool3d.wgsl): dx gets
// each output's gradient at the input its index names (the first maximum of
// its window) and 0 everywhere else, including the last row/column/plane of an
// odd size that no window covers. The windows do not overlap, so every input
// has at most one output to look at: each invocation *gathers* its own dx
// (is my position the saved argmax of my window?) instead of scattering, which
// needs no atomics and writes every element exactly once.
//
// general, maxpool3d_backward_k2: one invocation per input element.
// x4, maxpool3d_backward_k2_x4 (W % 4 == 0): one invocation per pair of
// outputs along x, writing the 16 inputs of its two windows as 4 vec4 rows
// from 2 loads each of dy and idx. (A first version with one invocation per 4
// inputs, reading the same dy/idx pair for each of the 4 rows, took 70 ms at
// 480 x 4 x 16^3 on lavapipe, the forward 24 ms.)
//
// *_relu (the pool after a conv3d with fused ReLU, autograd conv3d_relu_maxpool):
// also applies the ReLU's mask, reading the pooled values y. The gradient
// only reaches a window's argmax, where the conv output equals the pooled
// value, so "conv output > 0" there is "pooled > 0": the same numbers as
// relu_mask over the full conv output afterwards, without that extra pass
// over 8x as many elements (and its dispatch).

//! include common/index.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

//! include common/maxpool3d_params.wgsl
@group(0) @binding(1) var<storage, read> dy: array<f32>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read_write> dx: array<f32>;
@group(0) @binding(3) var<storage, read_write> dx4: array<vec4<f32>>;
// *_relu: the forward's pooled values.
@group(0) @binding(4) var<storage, read> pooled: array<f32>;

// dy[o], or 0 where the ReLU before the pool was off (pooled[o] <= 0).
fn masked_dy(o: u32) -> f32 {
    return select(0.0, dy[o], pooled[o] > 0.0);
}

// The output whose window holds input element i, or none (.y == 0u) where
// no window covers it (each entry point loads dy[o] its own way, so only the
// *_relu ones bind `pooled`).
fn k2_window(i: u32) -> vec2<u32> {
    let volume = p.d * p.h * p.w;
    let at = i % volume;
    let plane = i / volume;
    let ox = (at % p.w) / 2u;
    let oy = ((at / p.w) % p.h) / 2u;
    let oz = (at / (p.w * p.h)) / 2u;
    if ox < p.ow && oy < p.oh && oz < p.od {
        return vec2<u32>(((plane * p.od + oz) * p.oh + oy) * p.ow + ox, 1u);
    }
    return vec2<u32>(0u, 0u);
}

@compute @workgroup_size(WG)
fn maxpool3d_backward_k2(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let o = k2_window(i);
    var v = 0.0;
    if o.y == 1u {
        v = select(0.0, dy[o.x], idx[o.x] == i % (p.d * p.h * p.w));
    }
    dx[i] = v;
}

@compute @workgroup_size(WG)
fn maxpool3d_backward_k2_relu(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let o = k2_window(i);
    var v = 0.0;
    if o.y == 1u {
        v = select(0.0, masked_dy(o.x), idx[o.x] == i % (p.d * p.h * p.w));
    }
    dx[i] = v;
}

// Gradient of one window at input row `row` (flat z*H*W + y*W, 4-aligned x
// position x0): inputs x0, x0+1 from output 0 and x0+2, x0+3 from output 1.
fn window_row(at: u32, i0: u32, g0: f32, i1: u32, g1: f32) -> vec4<f32> {
    return vec4<f32>(select(0.0, g0, i0 == at), select(0.0, g0, i0 == at + 1u),
                     select(0.0, g1, i1 == at + 2u), select(0.0, g1, i1 == at + 3u));
}

// Output o of pair i: the first of its two outputs.
fn pair_out(at: Pair) -> u32 {
    return ((at.plane * p.od + at.oz) * p.oh + at.oy) * p.ow + 2u * at.xp;
}

// The 2 x 2 x 4 inputs of pair `at`'s two windows (first output o, gradients g0, g1).
fn write_pair(at: Pair, o: u32, g0: f32, g1: f32) {
    let i0 = idx[o];
    let i1 = idx[o + 1u];
    let w4 = p.w / 4u;
    let row00 = ((2u * at.oz) * p.h + 2u * at.oy) * p.w + 4u * at.xp;
    let row01 = row00 + p.w;
    let row10 = row00 + p.h * p.w;
    let row11 = row10 + p.w;
    let base4 = at.plane * p.d * p.h * w4;
    dx4[base4 + row00 / 4u] = window_row(row00, i0, g0, i1, g1);
    dx4[base4 + row01 / 4u] = window_row(row01, i0, g0, i1, g1);
    dx4[base4 + row10 / 4u] = window_row(row10, i0, g0, i1, g1);
    dx4[base4 + row11 / 4u] = window_row(row11, i0, g0, i1, g1);
}

@compute @workgroup_size(WG)
fn maxpool3d_backward_k2_x4(ids: FlatIds) {
    // One invocation per pair of outputs along x: its two windows cover a
    // 2 x 2 x 4 block of inputs, written as four vec4 rows. (Odd D or H leave a
    // last at.plane / row no window covers: the launcher zeroes dx first then.)
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let at = pair_at(i);
    let o = pair_out(at);
    write_pair(at, o, dy[o], dy[o + 1u]);
}

@compute @workgroup_size(WG)
fn maxpool3d_backward_k2_x4_relu(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let at = pair_at(i);
    let o = pair_out(at);
    write_pair(at, o, masked_dy(o), masked_dy(o + 1u));
}
