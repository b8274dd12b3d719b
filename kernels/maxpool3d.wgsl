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
