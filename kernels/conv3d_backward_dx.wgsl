// Backward of conv3d, part 2 of 3: dx (the math of the backward:
// common/conv3d_backward_params.wgsl).
//
// dx (x4c4 and x16c1: the general kernels; rows3x3_c1/_c4: the 3x3 row kernels, for the
// model's layers; measured on llvmpipe, 2 busy cores, 480 x 16^3, 1 -> 4:
// dx 190 ms with dx_x16c1 -> 74 ms with dx_rows3x3_c1; the forward is 87-89 ms).
// - pack_weights_t: w -> wt[(cib * Cout + co) * taps + tap] = vec4 of the weights
//   of input channels 4*cib .. 4*cib+3 (zero past Cin), for the c4 dx kernels.
// - dx_x4c4 (variant x4c4): dx as a correlation of g with the flipped, channel-transposed
//   weights (padding K-1-P, done by indexing, so any P and kernel shape work):
//   one invocation = 4 consecutive x outputs of 4 input channels, the window
//   over g sliding by one element per tap as in the forward.
// - dx_x16c1 (variant x16c1): the same for one input channel and 16 x outputs (four vec4
//   windows sliding together), for Cin = 1 or 2 where x4c4 would leave most of
//   its channel lanes idle.
// - dx_rows3x3_c1 / dx_rows3x3_c4 (variants rows3x3_c1 / rows3x3_c4, 3x3 in-plane kernel, padding 1, widths
//   multiples of 4): several output rows per invocation from aligned vec4 g
//   rows; see their comment below.
// - dx_strided: any stride (the launcher's choice whenever one is not 1): one
//   invocation per dx element sums w * g over the taps whose output position
//   (z + P - kz) / SD (likewise y, x) is a whole number inside the output;
//   raw weights, no packing.
// Loops over taps inside the 3x3 kernels are written out (no `for`), so the
// accumulators stay in registers (see conv3d_aligned.wgsl).

//! include common/index.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

//! include common/conv3d_backward_params.wgsl

@group(0) @binding(0) var<uniform> p: Params;

//! include common/conv3d_backward_rows.wgsl

// pack_weights_t
@group(0) @binding(1) var<storage, read> pack_w: array<f32>;
@group(0) @binding(2) var<storage, read_write> pack_out: array<vec4<f32>>;

// dx_x4c4 (dx_wt) and dx_x16c1 (dx_w)
@group(0) @binding(1) var<storage, read> dx_g: array<f32>;
@group(0) @binding(2) var<storage, read> dx_wt: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dx_w: array<f32>;
@group(0) @binding(3) var<storage, read_write> dx_out: array<f32>;
@compute @workgroup_size(64)
fn pack_weights_t(@builtin(global_invocation_id) gid: vec3<u32>) {
    let taps = p.kd * p.kh * p.kw;
    let i = gid.x; // over n_blk * Cout * taps
    if i >= p.count {
        return;
    }
    let tap = i % taps;
    let co = (i / taps) % p.cout;
    let cib = i / (taps * p.cout);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let ci = cib * 4u + j;
        if ci < p.cin {
            v[j] = pack_w[(co * p.cin + ci) * taps + tap];
        }
    }
    pack_out[i] = v;
}

// g at (row, ox), zero outside the row or when the row itself is outside.
fn load_g(row: u32, ox: i32, row_ok: bool) -> f32 {
    let inside = row_ok && ox >= 0 && ox < i32(p.ow);
    let v = dx_g[row + u32(clamp(ox, 0, i32(p.ow) - 1))];
    return select(0.0, v, inside);
}

@compute @workgroup_size(WG)
fn dx_x4c4(ids: FlatIds) {
    let cib = ids.wid.z;
    // Clamped, no early return (see dx_rows3x3_c4).
    let i_raw = flat_id(ids);
    let live = i_raw < p.n * p.d * p.h * p.n_xb;
    let i = min(i_raw, p.n * p.d * p.h * p.n_xb - 1u);
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let iy = r % p.h;
    r = r / p.h;
    let iz = r % p.d;
    let n = r / p.d;
    let ix0 = xb * 4u;
    let taps = p.kd * p.kh * p.kw;
    // The first tap visited along a row is kx = KW-1, whose window starts at
    // g x = ix0 + P - (KW-1); each next (smaller) kx slides it right by one.
    let b0 = i32(ix0) + i32(p.pad) - i32(p.kw - 1u);

    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var co = 0u; co < p.cout; co++) {
        let g_base = (n * p.cout + co) * p.od * p.oh * p.ow;
        let w_base = (cib * p.cout + co) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let oz = i32(iz + p.pad) - i32(kz);
            let z_ok = oz >= 0 && oz < i32(p.od);
            let zc = u32(clamp(oz, 0, i32(p.od) - 1));
            for (var ky = 0u; ky < p.kh; ky++) {
                let oy = i32(iy + p.pad) - i32(ky);
                let row_ok = z_ok && oy >= 0 && oy < i32(p.oh);
                let row = g_base + (zc * p.oh + u32(clamp(oy, 0, i32(p.oh) - 1))) * p.ow;
                let w_row = w_base + (kz * p.kh + ky) * p.kw + p.kw - 1u;
                var win = vec4<f32>(load_g(row, b0, row_ok), load_g(row, b0 + 1, row_ok),
                                    load_g(row, b0 + 2, row_ok), load_g(row, b0 + 3, row_ok));
                var wv = dx_wt[w_row];
                acc0 += win * wv.x;
                acc1 += win * wv.y;
                acc2 += win * wv.z;
                acc3 += win * wv.w;
                for (var s = 1u; s < p.kw; s++) {
                    win = vec4<f32>(win.yzw, load_g(row, b0 + i32(s) + 3, row_ok));
                    wv = dx_wt[w_row - s];
                    acc0 += win * wv.x;
                    acc1 += win * wv.y;
                    acc2 += win * wv.z;
                    acc3 += win * wv.w;
                }
            }
        }
    }

    let plane = p.d * p.h * p.w;
    let out_row = (iz * p.h + iy) * p.w + ix0;
    var accs = array<vec4<f32>, 4>(acc0, acc1, acc2, acc3);
    for (var j = 0u; j < 4u; j++) {
        let ci = cib * 4u + j;
        if ci >= p.cin || !live {
            break;
        }
        let base = (n * p.cin + ci) * plane + out_row;
        for (var t = 0u; t < 4u; t++) {
            if ix0 + t < p.w {
                dx_out[base + t] = accs[j][t];
            }
        }
    }
}

@compute @workgroup_size(WG)
fn dx_x16c1(ids: FlatIds) {
    let ci = ids.wid.z;
    let i = flat_id(ids);
    if i >= p.n * p.d * p.h * p.n_xb {
        return;
    }
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let iy = r % p.h;
    r = r / p.h;
    let iz = r % p.d;
    let n = r / p.d;
    let ix0 = xb * 16u;
    let taps = p.kd * p.kh * p.kw;
    let b0 = i32(ix0) + i32(p.pad) - i32(p.kw - 1u);

    // acc_k: x = ix0 + 4k .. ix0 + 4k + 3.
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var co = 0u; co < p.cout; co++) {
        let g_base = (n * p.cout + co) * p.od * p.oh * p.ow;
        let w_base = (co * p.cin + ci) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let oz = i32(iz + p.pad) - i32(kz);
            let z_ok = oz >= 0 && oz < i32(p.od);
            let zc = u32(clamp(oz, 0, i32(p.od) - 1));
            for (var ky = 0u; ky < p.kh; ky++) {
                let oy = i32(iy + p.pad) - i32(ky);
                let row_ok = z_ok && oy >= 0 && oy < i32(p.oh);
                let row = g_base + (zc * p.oh + u32(clamp(oy, 0, i32(p.oh) - 1))) * p.ow;
                let w_row = w_base + (kz * p.kh + ky) * p.kw + p.kw - 1u;
                var win0 = vec4<f32>(load_g(row, b0, row_ok), load_g(row, b0 + 1, row_ok),
                                     load_g(row, b0 + 2, row_ok), load_g(row, b0 + 3, row_ok));
                var win1 = vec4<f32>(load_g(row, b0 + 4, row_ok), load_g(row, b0 + 5, row_ok),
                                     load_g(row, b0 + 6, row_ok), load_g(row, b0 + 7, row_ok));
                var win2 = vec4<f32>(load_g(row, b0 + 8, row_ok), load_g(row, b0 + 9, row_ok),
                                     load_g(row, b0 + 10, row_ok), load_g(row, b0 + 11, row_ok));
                var win3 = vec4<f32>(load_g(row, b0 + 12, row_ok), load_g(row, b0 + 13, row_ok),
                                     load_g(row, b0 + 14, row_ok), load_g(row, b0 + 15, row_ok));
                var wv = dx_w[w_row];
                acc0 += win0 * wv;
                acc1 += win1 * wv;
                acc2 += win2 * wv;
                acc3 += win3 * wv;
                for (var s = 1u; s < p.kw; s++) {
                    win0 = vec4<f32>(win0.yzw, win1.x);
                    win1 = vec4<f32>(win1.yzw, win2.x);
                    win2 = vec4<f32>(win2.yzw, win3.x);
                    win3 = vec4<f32>(win3.yzw, load_g(row, b0 + i32(s) + 15, row_ok));
                    wv = dx_w[w_row - s];
                    acc0 += win0 * wv;
                    acc1 += win1 * wv;
                    acc2 += win2 * wv;
                    acc3 += win3 * wv;
                }
            }
        }
    }

    let base = (n * p.cin + ci) * p.d * p.h * p.w + (iz * p.h + iy) * p.w + ix0;
    var accs = array<vec4<f32>, 4>(acc0, acc1, acc2, acc3);
    for (var k = 0u; k < 4u; k++) {
        for (var t = 0u; t < 4u; t++) {
            if ix0 + 4u * k + t < p.w {
                dx_out[base + 4u * k + t] = accs[k][t];
            }
        }
    }
}

// dx_rows3x3_c1 / dx_rows3x3_c4: dx for a 3x3 in-plane kernel with padding 1
// and widths multiple of 4 (the model's layers at 16^3, 8^3, 4^3), written as
// the aligned forward of conv3d_aligned.wgsl run on g: aligned vec4 chunk
// loads of g rows, vec4 accumulators over 4 x positions, and several output
// rows per invocation so that each g row loaded feeds every output row it
// touches (3 kernel rows). The x window of g is the forward's with padding
// K-1-P (= 1, so the PAD override is 1 here as well) and the kernel flipped
// along x. Per (co, kz): c1 (one input channel, 4 rows) loads 6 g rows (18
// vec4) and 9 weights for 36 vec4 multiply-adds; c4 (4 input channels from
// pack_weights_t, 2 rows) loads 4 g rows and 9 vec4 weights for 72.
@group(0) @binding(1) var<storage, read> dxr_g4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> dxr_out4: array<vec4<f32>>;

fn g_chunk(row4: u32, ch: i32, ow4: u32, ok: bool) -> vec4<f32> {
    let inside = ok && ch >= 0 && ch < i32(ow4);
    let v = dxr_g4[row4 + u32(clamp(ch, 0, i32(ow4) - 1))];
    return select(vec4<f32>(0.0), v, inside);
}

// The NC chunks of g row oy of a plane (zeros outside).
fn g_row(plane4: u32, oy: i32, chunk0: i32, ow4: u32) -> Row {
    let ok = oy >= 0 && oy < i32(p.oh);
    let row4 = plane4 + u32(clamp(oy, 0, i32(p.oh) - 1)) * ow4;
    var r = Row();
    r[0] = g_chunk(row4, chunk0, ow4, ok);
    r[1] = g_chunk(row4, chunk0 + 1, ow4, ok);
    if NC > 2u { r[2] = g_chunk(row4, chunk0 + 2, ow4, ok); }
    return r;
}

// One kernel row (weights w0, w1, w2 at kx = 0, 1, 2) of g row r into a:
// dx[x] += w[kx] * g[x + 1 - kx], i.e. window s = 2 - kx.
fn taps_c1(a: ptr<function, vec4<f32>>, r: Row, w0: f32, w1: f32, w2: f32) {
    *a += window(r, 0u) * w2 + window(r, 1u) * w1 + window(r, 2u) * w0;
}

@compute @workgroup_size(WG)
fn dx_rows3x3_c1(ids: FlatIds) {
    let ci = ids.wid.z;
    let n_yb = (p.h + 3u) / 4u;
    // Clamped, no early return (see dx_rows3x3_c4).
    let i_raw = flat_id(ids);
    let live = i_raw < p.n * p.d * n_yb * p.n_xb;
    let i = min(i_raw, p.n * p.d * n_yb * p.n_xb - 1u);
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let iy0 = (r % n_yb) * 4u;
    r = r / n_yb;
    let iz = r % p.d;
    let n = r / p.d;
    let ow4 = p.ow / 4u;
    let chunk0 = i32(xb) - i32(PADC);
    // g rows oy0 .. oy0 + 5 feed output rows iy0 .. iy0 + 3.
    let oy0 = i32(iy0 + p.pad) - 2;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var co = 0u; co < p.cout; co++) {
        for (var kz = 0u; kz < p.kd; kz++) {
            let oz = i32(iz + p.pad) - i32(kz);
            if oz < 0 || oz >= i32(p.od) {
                continue;
            }
            let plane4 = ((n * p.cout + co) * p.od + u32(oz)) * p.oh * ow4;
            let wb = ((co * p.cin + ci) * p.kd + kz) * 9u;
            // w[ky][kx] = dx_w[wb + 3 ky + kx].
            let w00 = dx_w[wb];
            let w01 = dx_w[wb + 1u];
            let w02 = dx_w[wb + 2u];
            let w10 = dx_w[wb + 3u];
            let w11 = dx_w[wb + 4u];
            let w12 = dx_w[wb + 5u];
            let w20 = dx_w[wb + 6u];
            let w21 = dx_w[wb + 7u];
            let w22 = dx_w[wb + 8u];
            // Output row q takes g row q + 2 - ky.
            var g = g_row(plane4, oy0, chunk0, ow4);
            taps_c1(&a0, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 1, chunk0, ow4);
            taps_c1(&a0, g, w10, w11, w12);
            taps_c1(&a1, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 2, chunk0, ow4);
            taps_c1(&a0, g, w00, w01, w02);
            taps_c1(&a1, g, w10, w11, w12);
            taps_c1(&a2, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 3, chunk0, ow4);
            taps_c1(&a1, g, w00, w01, w02);
            taps_c1(&a2, g, w10, w11, w12);
            taps_c1(&a3, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 4, chunk0, ow4);
            taps_c1(&a2, g, w00, w01, w02);
            taps_c1(&a3, g, w10, w11, w12);
            g = g_row(plane4, oy0 + 5, chunk0, ow4);
            taps_c1(&a3, g, w00, w01, w02);
        }
    }
    let w4 = p.w / 4u;
    let o = (((n * p.cin + ci) * p.d + iz) * p.h + iy0) * w4 + xb;
    if !live {
        return;
    }
    dxr_out4[o] = a0;
    if iy0 + 1u < p.h { dxr_out4[o + w4] = a1; }
    if iy0 + 2u < p.h { dxr_out4[o + 2u * w4] = a2; }
    if iy0 + 3u < p.h { dxr_out4[o + 3u * w4] = a3; }
}

alias Acc = array<vec4<f32>, 4>;

// As taps_c1 for 4 input channels: a[j] is channel 4 cib + j, the weights
// vec4 over those channels.
fn taps_c4(a: ptr<function, Acc>, r: Row, w0: vec4<f32>, w1: vec4<f32>, w2: vec4<f32>) {
    let s0 = window(r, 0u);
    let s1 = window(r, 1u);
    let s2 = window(r, 2u);
    (*a)[0] += s0 * w2.x + s1 * w1.x + s2 * w0.x;
    (*a)[1] += s0 * w2.y + s1 * w1.y + s2 * w0.y;
    (*a)[2] += s0 * w2.z + s1 * w1.z + s2 * w0.z;
    (*a)[3] += s0 * w2.w + s1 * w1.w + s2 * w0.w;
}

@compute @workgroup_size(WG)
fn dx_rows3x3_c4(ids: FlatIds) {
    let cib = ids.wid.z;
    let n_yb = (p.h + 1u) / 2u;
    // Lanes past the end compute on a clamped index and skip the stores: an
    // early `return` makes the rest non-uniform control flow, and llvmpipe
    // then gathers the (uniform) weight loads per lane.
    let i_raw = flat_id(ids);
    let live = i_raw < p.n * p.d * n_yb * p.n_xb;
    let i = min(i_raw, p.n * p.d * n_yb * p.n_xb - 1u);
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let iy0 = (r % n_yb) * 2u;
    r = r / n_yb;
    let iz = r % p.d;
    let n = r / p.d;
    let ow4 = p.ow / 4u;
    let chunk0 = i32(xb) - i32(PADC);
    let oy0 = i32(iy0 + p.pad) - 2;
    let taps = p.kd * 9u;
    var a0 = Acc();
    var a1 = Acc();
    for (var co = 0u; co < p.cout; co++) {
        for (var kz = 0u; kz < p.kd; kz++) {
            let oz = i32(iz + p.pad) - i32(kz);
            if oz < 0 || oz >= i32(p.od) {
                continue;
            }
            let plane4 = ((n * p.cout + co) * p.od + u32(oz)) * p.oh * ow4;
            let wb = (cib * p.cout + co) * taps + kz * 9u;
            let w00 = dx_wt[wb];
            let w01 = dx_wt[wb + 1u];
            let w02 = dx_wt[wb + 2u];
            let w10 = dx_wt[wb + 3u];
            let w11 = dx_wt[wb + 4u];
            let w12 = dx_wt[wb + 5u];
            let w20 = dx_wt[wb + 6u];
            let w21 = dx_wt[wb + 7u];
            let w22 = dx_wt[wb + 8u];
            var g = g_row(plane4, oy0, chunk0, ow4);
            taps_c4(&a0, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 1, chunk0, ow4);
            taps_c4(&a0, g, w10, w11, w12);
            taps_c4(&a1, g, w20, w21, w22);
            g = g_row(plane4, oy0 + 2, chunk0, ow4);
            taps_c4(&a0, g, w00, w01, w02);
            taps_c4(&a1, g, w10, w11, w12);
            g = g_row(plane4, oy0 + 3, chunk0, ow4);
            taps_c4(&a1, g, w00, w01, w02);
        }
    }
    let w4 = p.w / 4u;
    let plane = p.d * p.h * w4;
    let o = (n * p.cin + cib * 4u) * plane + (iz * p.h + iy0) * w4 + xb;
    let rows = select(1u, 2u, iy0 + 1u < p.h);
    if !live {
        return;
    }
    // Written out per channel: a dynamic index would move a0/a1 to memory.
    store_rows(o, w4, rows, a0[0], a1[0]);
    if cib * 4u + 1u < p.cin { store_rows(o + plane, w4, rows, a0[1], a1[1]); }
    if cib * 4u + 2u < p.cin { store_rows(o + 2u * plane, w4, rows, a0[2], a1[2]); }
    if cib * 4u + 3u < p.cin { store_rows(o + 3u * plane, w4, rows, a0[3], a1[3]); }
}

fn store_rows(o: u32, w4: u32, rows: u32, v0: vec4<f32>, v1: vec4<f32>) {
    dxr_out4[o] = v0;
    if rows > 1u {
        dxr_out4[o + w4] = v1;
    }
}

// The output position o = (i + P - k) / s of input i and tap k along one
// axis, or -1 when it is not a whole number inside 0..n.
fn strided_out(i: u32, k: u32, s: u32, n: u32) -> i32 {
    let t = i32(i + p.pad) - i32(k);
    if t < 0 || t % i32(s) != 0 || t / i32(s) >= i32(n) {
        return -1;
    }
    return t / i32(s);
}

@compute @workgroup_size(WG)
fn dx_strided(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.count {
        return;
    }
    let ix = i % p.w;
    var r = i / p.w;
    let iy = r % p.h;
    r = r / p.h;
    let iz = r % p.d;
    r = r / p.d;
    let ci = r % p.cin;
    let n = r / p.cin;
    let taps = p.kd * p.kh * p.kw;
    var acc = 0.0;
    for (var co = 0u; co < p.cout; co++) {
        let g_base = (n * p.cout + co) * p.od * p.oh * p.ow;
        let w_base = (co * p.cin + ci) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let oz = strided_out(iz, kz, p.sd, p.od);
            if oz < 0 {
                continue;
            }
            for (var ky = 0u; ky < p.kh; ky++) {
                let oy = strided_out(iy, ky, p.sh, p.oh);
                if oy < 0 {
                    continue;
                }
                let g_row = g_base + (u32(oz) * p.oh + u32(oy)) * p.ow;
                let w_row = w_base + (kz * p.kh + ky) * p.kw;
                for (var kx = 0u; kx < p.kw; kx++) {
                    let ox = strided_out(ix, kx, p.sw, p.ow);
                    if ox >= 0 {
                        acc += dx_w[w_row + kx] * dx_g[g_row + u32(ox)];
                    }
                }
            }
        }
    }
    dx_out[i] = acc;
}
