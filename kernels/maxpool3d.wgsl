// 3D max pooling, kernel 2, stride 2, no padding (PyTorch max_pool3d(x, 2,
// return_indices=True)): x [N, C, D, H, W] -> y [N, C, D/2, H/2, W/2] (floor),
// plus idx = flat position z*H*W + y*W + x of each maximum inside its (n, c)
// input volume, kept for the backward (scatter of the gradient).
//
// v1: one invocation per output element; the 8 window values are read and
// compared in (z, y, x) scan order with a strict >, so ties keep the first.

struct Params {
    // Number of outputs, and the input / output spatial sizes.
    n_out: u32,
    d: u32,
    h: u32,
    w: u32,
    od: u32,
    oh: u32,
    ow: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> idx: array<u32>;

@compute @workgroup_size(64)
fn maxpool3d_k2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= p.n_out {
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
