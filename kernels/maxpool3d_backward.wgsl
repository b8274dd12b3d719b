// Backward of maxpool3d (kernel 2, stride 2, floor; maxpool3d.wgsl): dx gets
// each output's gradient at the input its index names (the first maximum of
// its window) and 0 everywhere else, including the last row/column/plane of an
// odd size that no window covers. The windows do not overlap, so every input
// has at most one output to look at: each invocation *gathers* its own dx
// (is my position the saved argmax of my window?) instead of scattering, which
// needs no atomics and writes every element exactly once.
//
// v1, maxpool3d_backward_k2: one invocation per input element.
// v2, maxpool3d_backward_k2_x4 (W % 4 == 0): one invocation per 4 inputs along
// x, which are exactly the two windows of one output pair: 2 loads of dy and
// idx each, one vec4 store.

struct Params {
    // Input elements (k2) or groups of 4 along x (k2_x4).
    count: u32,
    d: u32,
    h: u32,
    w: u32,
    od: u32,
    oh: u32,
    ow: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> dy: array<f32>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read_write> dx: array<f32>;
@group(0) @binding(3) var<storage, read_write> dx4: array<vec4<f32>>;

fn flat_id(wid: vec3<u32>, lid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * 64u + lid.x;
}

@compute @workgroup_size(64)
fn maxpool3d_backward_k2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                         @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(wid, lid, nwg);
    if i >= p.count {
        return;
    }
    let volume = p.d * p.h * p.w;
    let at = i % volume;
    let plane = i / volume;
    let x = at % p.w;
    let y = (at / p.w) % p.h;
    let z = at / (p.w * p.h);
    let ox = x / 2u;
    let oy = y / 2u;
    let oz = z / 2u;
    var v = 0.0;
    if ox < p.ow && oy < p.oh && oz < p.od {
        let o = ((plane * p.od + oz) * p.oh + oy) * p.ow + ox;
        v = select(0.0, dy[o], idx[o] == at);
    }
    dx[i] = v;
}

@compute @workgroup_size(64)
fn maxpool3d_backward_k2_x4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                            @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(wid, lid, nwg);
    if i >= p.count {
        return;
    }
    let w4 = p.w / 4u;
    let xq = i % w4;
    var r = i / w4;
    let y = r % p.h;
    r = r / p.h;
    let z = r % p.d;
    let plane = r / p.d;
    let oy = y / 2u;
    let oz = z / 2u;
    var v = vec4<f32>(0.0);
    if oy < p.oh && oz < p.od {
        let at = (z * p.h + y) * p.w + 4u * xq;
        let o = ((plane * p.od + oz) * p.oh + oy) * p.ow + 2u * xq;
        let i0 = idx[o];
        let i1 = idx[o + 1u];
        let g0 = dy[o];
        let g1 = dy[o + 1u];
        v = vec4<f32>(select(0.0, g0, i0 == at), select(0.0, g0, i0 == at + 1u),
                      select(0.0, g1, i1 == at + 2u), select(0.0, g1, i1 == at + 3u));
    }
    dx4[i] = v;
}
