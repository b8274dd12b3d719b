// 3D convolution, stride 1, zero padding: same math, layouts and Params as
// conv3d.wgsl (weights packed there by pack_weights), for one input channel
// and a 3x3x3 kernel with widths multiples of 4: the contact module's first
// layer (a 1-channel heatmap, 960 volumes of 16^3 in the small-preset step).
//
// column (changes from aligned, conv3d_aligned.wgsl): measured on llvmpipe, 960 x 16^3,
// 1 -> 4 channels, busy 2 cores: see src/ops/conv3d.rs.
// - One invocation walks a whole column of output rows (n, oz, 4-wide x block)
//   down y instead of computing two rows. The three input rows of each of the
//   three kernel planes roll (r0 <- r1 <- r2), so each output row costs 3 new
//   input rows (3 x NC aligned vec4 loads) for all 27 taps x 4 output channels
//   (108 vec4 multiply-adds): about 12 per load, where aligned spent 12 loads per
//   72 (6 per load). On llvmpipe a load with a per-lane address is a scalar
//   loop over the lanes, so loads, not arithmetic, bound these kernels.
// - With one input channel there is no channel loop to keep the rolling rows
//   alive across, which is why this variant is limited to Cin = 1.
// - PAD is an override constant (the window offset folds at pipeline
//   creation); the tap loops are written out, no `for`, as in aligned.

//! include common/conv3d_params.wgsl

override PAD: u32 = 1u;
// The window of output block xb starts at input x = 4*xb - PAD, which is
// element OFF of chunk xb - PADC; its 6 elements span NC chunks.
override PADC: u32 = (PAD + 3u) / 4u;
override OFF: u32 = 4u * PADC - PAD;
override NC: u32 = (OFF + 5u) / 4u + 1u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wp: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y4: array<vec4<f32>>;

alias Row = array<vec4<f32>, 3>;
// Accumulators of one output row: [j] = output channel 4*cob + j at x..x+3.
alias Acc = array<vec4<f32>, 4>;

fn pick(r: Row, e: u32) -> f32 {
    return r[e / 4u][e % 4u];
}

fn window(r: Row, kx: u32) -> vec4<f32> {
    let s = OFF + kx;
    return vec4<f32>(pick(r, s), pick(r, s + 1u), pick(r, s + 2u), pick(r, s + 3u));
}

fn load_chunk(row4: u32, ch: i32, w4: u32, row_ok: bool) -> vec4<f32> {
    let ok = row_ok && ch >= 0 && ch < i32(w4);
    let v = x4[row4 + u32(clamp(ch, 0, i32(w4) - 1))];
    return select(vec4<f32>(0.0), v, ok);
}

// The NC chunks of input row iy of plane `plane4` (zeros outside the volume).
fn load_row(plane4: u32, z_ok: bool, iy: i32, chunk0: i32, w4: u32) -> Row {
    let row_ok = z_ok && iy >= 0 && iy < i32(p.h);
    let row4 = plane4 + u32(clamp(iy, 0, i32(p.h) - 1)) * w4;
    var r = Row();
    r[0] = load_chunk(row4, chunk0, w4, row_ok);
    r[1] = load_chunk(row4, chunk0 + 1, w4, row_ok);
    if NC > 2u { r[2] = load_chunk(row4, chunk0 + 2, w4, row_ok); }
    return r;
}

fn for_tap(a: ptr<function, Acc>, win: vec4<f32>, wv: vec4<f32>) {
    (*a)[0] += win * wv.x;
    (*a)[1] += win * wv.y;
    (*a)[2] += win * wv.z;
    (*a)[3] += win * wv.w;
}

// Weights of one kernel plane, [ky * 3 + kx].
alias Plane = array<vec4<f32>, 9>;

fn load_plane(wb: u32) -> Plane {
    return Plane(wp[wb], wp[wb + 1u], wp[wb + 2u], wp[wb + 3u], wp[wb + 4u], wp[wb + 5u],
                 wp[wb + 6u], wp[wb + 7u], wp[wb + 8u]);
}

// Taps (ky, 0..2) from input row r.
fn row_taps(a: ptr<function, Acc>, r: Row, wl: Plane, ky: u32) {
    for_tap(a, window(r, 0u), wl[ky * 3u]);
    for_tap(a, window(r, 1u), wl[ky * 3u + 1u]);
    for_tap(a, window(r, 2u), wl[ky * 3u + 2u]);
}

// One kernel plane over input rows r0, r1, r2.
fn plane_taps(a: ptr<function, Acc>, r0: Row, r1: Row, r2: Row, wl: Plane) {
    row_taps(a, r0, wl, 0u);
    row_taps(a, r1, wl, 1u);
    row_taps(a, r2, wl, 2u);
}

fn plane_base(n: u32, iz: i32, w4: u32) -> u32 {
    return (n * p.d + u32(clamp(iz, 0, i32(p.d) - 1))) * p.h * w4;
}

fn plane_ok(iz: i32) -> bool {
    return iz >= 0 && iz < i32(p.d);
}

fn act(v: vec4<f32>, relu: bool) -> vec4<f32> {
    return select(v, max(v, vec4<f32>(0.0)), relu);
}

@compute @workgroup_size(64)
fn conv3d_column_c1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let cob = wid.z;
    // No early return for lanes past the end: they compute on a clamped
    // index and skip the stores. A `return` makes the rest of the shader
    // non-uniform control flow, and llvmpipe then turns every load with a
    // uniform address (weights, bias) into a per-lane gather (2x slower).
    let i_raw = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let live = i_raw < p.n * p.od * p.n_xb;
    let i = min(i_raw, p.n * p.od * p.n_xb - 1u);
    let xb = i % p.n_xb;
    let r = i / p.n_xb;
    let oz = r % p.od;
    let n = r / p.od;
    let w4 = p.w / 4u;
    let chunk0 = i32(xb) - i32(PADC);
    let iz0 = i32(oz) - i32(PAD);
    let pa = plane_base(n, iz0, w4);
    let pb = plane_base(n, iz0 + 1, w4);
    let pc = plane_base(n, iz0 + 2, w4);
    let oka = plane_ok(iz0);
    let okb = plane_ok(iz0 + 1);
    let okc = plane_ok(iz0 + 2);
    // All 27 weights stay in registers for the walk: reloading them per row
    // made as many loads as the input rows themselves.
    let wa = load_plane(cob * 27u);
    let wbp = load_plane(cob * 27u + 9u);
    let wc = load_plane(cob * 27u + 18u);
    let iy0 = -i32(PAD);
    var a0 = load_row(pa, oka, iy0, chunk0, w4);
    var a1 = load_row(pa, oka, iy0 + 1, chunk0, w4);
    var b0 = load_row(pb, okb, iy0, chunk0, w4);
    var b1 = load_row(pb, okb, iy0 + 1, chunk0, w4);
    var c0 = load_row(pc, okc, iy0, chunk0, w4);
    var c1 = load_row(pc, okc, iy0 + 1, chunk0, w4);

    let ow4 = p.ow / 4u;
    let out_plane4 = p.od * p.oh * ow4;
    let use_bias = (p.flags & 1u) != 0u;
    let use_relu = (p.flags & 2u) != 0u;
    let co0 = cob * 4u;
    var b = vec4<f32>(0.0);
    if use_bias {
        b.x = bias[min(co0, p.cout - 1u)];
        b.y = bias[min(co0 + 1u, p.cout - 1u)];
        b.z = bias[min(co0 + 2u, p.cout - 1u)];
        b.w = bias[min(co0 + 3u, p.cout - 1u)];
    }
    let o0 = (n * p.cout + co0) * out_plane4 + oz * p.oh * ow4 + xb;
    for (var oy = 0u; oy < p.oh; oy++) {
        let iy = iy0 + i32(oy) + 2;
        let a2 = load_row(pa, oka, iy, chunk0, w4);
        let b2 = load_row(pb, okb, iy, chunk0, w4);
        let c2 = load_row(pc, okc, iy, chunk0, w4);
        var acc = Acc();
        plane_taps(&acc, a0, a1, a2, wa);
        plane_taps(&acc, b0, b1, b2, wbp);
        plane_taps(&acc, c0, c1, c2, wc);
        let o = o0 + oy * ow4;
        if !live {
            continue;
        }
        y4[o] = act(acc[0] + b.x, use_relu);
        if co0 + 1u < p.cout { y4[o + out_plane4] = act(acc[1] + b.y, use_relu); }
        if co0 + 2u < p.cout { y4[o + 2u * out_plane4] = act(acc[2] + b.z, use_relu); }
        if co0 + 3u < p.cout { y4[o + 3u * out_plane4] = act(acc[3] + b.w, use_relu); }
        a0 = a1;
        a1 = a2;
        b0 = b1;
        b1 = b2;
        c0 = c1;
        c1 = c2;
    }
}
