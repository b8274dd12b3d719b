// 3D max pooling, kernel 2, stride 2, no padding (PyTorch max_pool3d(x, 2,
// return_indices=True)): x [N, C, D, H, W] -> y [N, C, D/2, H/2, W/2] (floor),
// plus idx = flat position z*H*W + y*W + x of each maximum inside its (n, c)
// input volume, kept for the backward (scatter of the gradient).
//
// general, maxpool3d_k2: one invocation per output element; the 8 window values are
// read and compared in (z, y, x) scan order with a strict >, so ties keep the
// first.
// x4, maxpool3d_k2_x4 (W % 4 == 0): one invocation per pair of outputs along
// x, reading its 2x2 rows of 4 inputs as 4 aligned vec4 loads instead of 16
// scalar loads (per-lane loads dominate on llvmpipe). Same scan order.
// row16, maxpool3d_k2_row16 (W == 16, the contact module's first pool): one
// invocation per output row of 8, its 4 input rows as 4 mat4x4 loads and its
// values and indices as 2 vec4 stores each: 8 accesses for 8 outputs where
// x4 needs 32 (on llvmpipe an access costs about the same per lane whatever
// its width, docs/performance.md change 12). Same scan order.

//! include common/index.wgsl
//! include common/maxpool3d_params.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> idx: array<u32>;

@compute @workgroup_size(WG)
fn maxpool3d_k2(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let ox = i % p.ow;
    var r = i / p.ow;
    let oy = r % p.oh;
    r = r / p.oh;
    let oz = r % p.od;
    let plane = r / p.od;
    let base = plane * p.d * p.h * p.w;
    var best = 0.0;
    var best_at = 0u;
    for (var dz = 0u; dz < 2u; dz++) {
        for (var dy = 0u; dy < 2u; dy++) {
            let row = ((2u * oz + dz) * p.h + 2u * oy + dy) * p.w + 2u * ox;
            for (var dx = 0u; dx < 2u; dx++) {
                let v = x[base + row + dx];
                let first = dz == 0u && dy == 0u && dx == 0u;
                if first || v > best {
                    best = v;
                    best_at = row + dx;
                }
            }
        }
    }
    y[i] = best;
    idx[i] = best_at;
}

struct Best {
    v: f32,
    at: u32,
}

// The running maximum after seeing v at flat position at (strict >: the first
// of equal values stays).
fn take(best: Best, v: f32, at: u32) -> Best {
    if v > best.v {
        return Best(v, at);
    }
    return best;
}

// Maximum of one output's window: columns c, c+1 of the four rows, in
// (z, y, x) scan order.
fn window_max(q00: vec2<f32>, q01: vec2<f32>, q10: vec2<f32>, q11: vec2<f32>,
              r00: u32, r01: u32, r10: u32, r11: u32) -> Best {
    var b = Best(q00.x, r00);
    b = take(b, q00.y, r00 + 1u);
    b = take(b, q01.x, r01);
    b = take(b, q01.y, r01 + 1u);
    b = take(b, q10.x, r10);
    b = take(b, q10.y, r10 + 1u);
    b = take(b, q11.x, r11);
    b = take(b, q11.y, r11 + 1u);
    return b;
}

@compute @workgroup_size(WG)
fn maxpool3d_k2_x4(ids: FlatIds) {
    // Output pairs: p.count counts pairs here, p.ow the output width.
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let at = pair_at(i);
    let base = at.plane * p.d * p.h * p.w;
    // Rows (z, y) = (2oz, 2oy), (2oz, 2oy+1), (2oz+1, 2oy), (2oz+1, 2oy+1).
    let row00 = ((2u * at.oz) * p.h + 2u * at.oy) * p.w;
    let row01 = row00 + p.w;
    let row10 = row00 + p.h * p.w;
    let row11 = row10 + p.w;
    let q00 = x4[(base + row00) / 4u + at.xp];
    let q01 = x4[(base + row01) / 4u + at.xp];
    let q10 = x4[(base + row10) / 4u + at.xp];
    let q11 = x4[(base + row11) / 4u + at.xp];
    let x0 = 4u * at.xp;
    let left = window_max(q00.xy, q01.xy, q10.xy, q11.xy,
                          row00 + x0, row01 + x0, row10 + x0, row11 + x0);
    let right = window_max(q00.zw, q01.zw, q10.zw, q11.zw,
                           row00 + x0 + 2u, row01 + x0 + 2u, row10 + x0 + 2u, row11 + x0 + 2u);
    let o = ((at.plane * p.od + at.oz) * p.oh + at.oy) * p.ow + 2u * at.xp;
    y[o] = left.v;
    idx[o] = left.at;
    y[o + 1u] = right.v;
    idx[o + 1u] = right.at;
}

@group(0) @binding(1) var<storage, read> x16: array<mat4x4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> idx4: array<vec4<u32>>;

// Output ox's window in a row quarter: columns 2ox, 2ox + 1 are components
// 2(ox % 2) and 2(ox % 2) + 1 of quarter ox / 2.
fn half(q: vec4<f32>, second: bool) -> vec2<f32> {
    return select(q.xy, q.zw, second);
}

fn row_out(q00: mat4x4<f32>, q01: mat4x4<f32>, q10: mat4x4<f32>, q11: mat4x4<f32>,
           r00: u32, r01: u32, r10: u32, r11: u32, ox: u32) -> Best {
    let k = ox / 2u;
    let s = (ox % 2u) == 1u;
    let x0 = 2u * ox;
    return window_max(half(q00[k], s), half(q01[k], s), half(q10[k], s), half(q11[k], s),
                      r00 + x0, r01 + x0, r10 + x0, r11 + x0);
}

@compute @workgroup_size(WG)
fn maxpool3d_k2_row16(ids: FlatIds) {
    // Output rows: p.count counts them here.
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let oy = i % p.oh;
    let oz = (i / p.oh) % p.od;
    let plane = i / (p.oh * p.od);
    // Rows (z, y) = (2oz, 2oy), (2oz, 2oy+1), (2oz+1, 2oy), (2oz+1, 2oy+1),
    // as flat positions in the plane and as row indices.
    let row00 = ((2u * oz) * p.h + 2u * oy) * 16u;
    let row01 = row00 + 16u;
    let row10 = row00 + p.h * 16u;
    let row11 = row10 + 16u;
    let base = plane * p.d * p.h;
    let q00 = x16[base + row00 / 16u];
    let q01 = x16[base + row01 / 16u];
    let q10 = x16[base + row10 / 16u];
    let q11 = x16[base + row11 / 16u];
    let b0 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 0u);
    let b1 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 1u);
    let b2 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 2u);
    let b3 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 3u);
    let b4 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 4u);
    let b5 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 5u);
    let b6 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 6u);
    let b7 = row_out(q00, q01, q10, q11, row00, row01, row10, row11, 7u);
    let o = (((plane * p.od + oz) * p.oh + oy) * 8u) / 4u;
    y4[o] = vec4<f32>(b0.v, b1.v, b2.v, b3.v);
    y4[o + 1u] = vec4<f32>(b4.v, b5.v, b6.v, b7.v);
    idx4[o] = vec4<u32>(b0.at, b1.at, b2.at, b3.at);
    idx4[o + 1u] = vec4<u32>(b4.at, b5.at, b6.at, b7.at);
}
