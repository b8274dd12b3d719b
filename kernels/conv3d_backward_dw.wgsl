// Backward of conv3d, part 3 of 3: dw and db (the math of the backward:
// common/conv3d_backward_params.wgsl).
//
// dw and db (variant general, and rows3x3 the 3x3 row kernel; measured on
// llvmpipe, 2 busy cores, 480 x 16^3, 1 -> 4: dw 457 ms with dw_general ->
// 60-70 ms with dw_rows3x3; the forward is 87-89 ms).
// - dw_general (variant general): one invocation = one weight (or bias) element over one
//   chunk of output rows (n, z, y); scalar loads, any shape.
// - dw_rows3x3 (variant rows3x3, 3x3 in-plane kernel, W and OW multiples of 4; PAD an
//   override constant): one invocation = 4 output channels x 1 input channel x
//   one kz plane of the kernel, all 9 (ky, kx) taps, over a chunk of "columns"
//   (n, z, 4-wide x block), walking each column down y. Accumulators are vec4
//   over the 4 x positions (36 of them, summed across lanes at the end); the
//   three input rows a step needs roll (r0 <- r1 <- r2), so a step costs one
//   new input row (3 aligned vec4 loads) and 4 vec4 loads of g for 36 vec4
//   multiply-adds. The bias sums ride along in the (ci 0, kz 0) invocations.
// - sum_partials: partial[c, e] over chunks c in groups of `chunk`, in order;
//   the launcher repeats it until one chunk is left.
// Loops over taps inside the 3x3 kernel are written out (no `for`), so the
// accumulators stay in registers (see conv3d_aligned.wgsl).

//! include common/index.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

//! include common/conv3d_backward_params.wgsl

@group(0) @binding(0) var<uniform> p: Params;

//! include common/conv3d_backward_rows.wgsl

// dw_general
@group(0) @binding(1) var<storage, read> dw_x: array<f32>;
@group(0) @binding(2) var<storage, read> dw_g: array<f32>;
@group(0) @binding(3) var<storage, read_write> partial: array<f32>;
// dw_rows3x3 (binding 3 as dw_general)
@group(0) @binding(1) var<storage, read> dw_x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dw_g4: array<vec4<f32>>;

// sum_partials
@group(0) @binding(1) var<storage, read> sum_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> sum_out: array<f32>;

@compute @workgroup_size(WG)
fn dw_general(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n_chunks * p.n_out {
        return;
    }
    let e = i % p.n_out;
    let c = i / p.n_out;
    let taps = p.kd * p.kh * p.kw;
    let n_w = p.cout * p.cin * taps;
    let is_bias = e >= n_w;
    // Weight element e = (co, ci, kz, ky, kx), or bias co = e - n_w.
    var co = e - n_w;
    var ci = 0u;
    var kz = 0u;
    var ky = 0u;
    var kx = 0u;
    if !is_bias {
        kx = e % p.kw;
        ky = (e / p.kw) % p.kh;
        kz = (e / (p.kw * p.kh)) % p.kd;
        ci = (e / taps) % p.cin;
        co = e / (taps * p.cin);
    }
    // Output x range whose input x * SW + kx - P lies inside the row:
    // ceil((P - kx) / SW) <= x < ceil((W + P - kx) / SW).
    let sw = i32(p.sw);
    let x_lo = u32((max(i32(p.pad) - i32(kx), 0) + sw - 1) / sw);
    let x_hi = u32(clamp((i32(p.w + p.pad) - i32(kx) + sw - 1) / sw, 0, i32(p.ow)));
    let row_end = min((c + 1u) * p.chunk, p.total);
    var acc = 0.0;
    for (var row = c * p.chunk; row < row_end; row++) {
        let oy = row % p.oh;
        let oz = (row / p.oh) % p.od;
        let n = row / (p.oh * p.od);
        let g_row = ((n * p.cout + co) * p.od + oz) * p.oh * p.ow + oy * p.ow;
        if is_bias {
            for (var ox = 0u; ox < p.ow; ox++) {
                acc += dw_g[g_row + ox];
            }
            continue;
        }
        let iz = i32(oz * p.sd + kz) - i32(p.pad);
        let iy = i32(oy * p.sh + ky) - i32(p.pad);
        if iz < 0 || iz >= i32(p.d) || iy < 0 || iy >= i32(p.h) {
            continue;
        }
        // x index of output ox is x_row + ox * SW (x_row may start before the row).
        let x_row = i32((((n * p.cin + ci) * p.d + u32(iz)) * p.h + u32(iy)) * p.w) + i32(kx)
            - i32(p.pad);
        for (var ox = x_lo; ox < x_hi; ox++) {
            acc += dw_g[g_row + ox] * dw_x[u32(x_row + i32(ox) * sw)];
        }
    }
    partial[c * p.n_out + e] = acc;
}

// Accumulators of one output channel: [ky * 3 + kx], vec4 over 4 x positions.
alias Taps = array<vec4<f32>, 9>;
fn x_chunk(row4: u32, ch: i32, w4: u32, ok: bool) -> vec4<f32> {
    let inside = ok && ch >= 0 && ch < i32(w4);
    let v = dw_x4[row4 + u32(clamp(ch, 0, i32(w4) - 1))];
    return select(vec4<f32>(0.0), v, inside);
}

// The NC chunks of input row iy of a plane (zeros outside the volume).
fn x_row(plane4: u32, z_ok: bool, iy: i32, chunk0: i32, w4: u32) -> Row {
    let ok = z_ok && iy >= 0 && iy < i32(p.h);
    let row4 = plane4 + u32(clamp(iy, 0, i32(p.h) - 1)) * w4;
    var r = Row();
    r[0] = x_chunk(row4, chunk0, w4, ok);
    r[1] = x_chunk(row4, chunk0 + 1, w4, ok);
    if NC > 2u { r[2] = x_chunk(row4, chunk0 + 2, w4, ok); }
    return r;
}


// The three kx taps of kernel row ky, fed by input row r.
fn row_taps(a: ptr<function, Taps>, r: Row, ky: u32, g: vec4<f32>) {
    (*a)[ky * 3u] += window(r, 0u) * g;
    (*a)[ky * 3u + 1u] += window(r, 1u) * g;
    (*a)[ky * 3u + 2u] += window(r, 2u) * g;
}

fn row_step(a: ptr<function, Taps>, r0: Row, r1: Row, r2: Row, g: vec4<f32>) {
    row_taps(a, r0, 0u, g);
    row_taps(a, r1, 1u, g);
    row_taps(a, r2, 2u, g);
}

fn sum4(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

fn write_taps(a: Taps, base: u32) {
    for (var t = 0u; t < 9u; t++) {
        partial[base + t] = sum4(a[t]);
    }
}

@compute @workgroup_size(WG)
fn dw_rows3x3(ids: FlatIds) {
    // Weight block (cob, ci, kz) = ids.wid.z; chunk = the flat x/y index.
    let kz = ids.wid.z % p.kd;
    let ci = (ids.wid.z / p.kd) % p.cin;
    let cob = ids.wid.z / (p.kd * p.cin);
    // An early return here (unlike the dx kernels, which clamp): this kernel
    // has no uniform-address loads to lose, and its few chunks leave many
    // lanes of the last workgroup idle, which must not redo a chunk.
    let c = flat_id(ids);
    if c >= p.n_chunks {
        return;
    }
    let w4 = p.w / 4u;
    let ow4 = p.ow / 4u;
    let g_plane4 = p.od * p.oh * ow4;
    // Output channels past Cout read channel Cout-1; their sums are dropped.
    let co0 = min(cob * 4u, p.cout - 1u);
    let co1 = min(cob * 4u + 1u, p.cout - 1u);
    let co2 = min(cob * 4u + 2u, p.cout - 1u);
    let co3 = min(cob * 4u + 3u, p.cout - 1u);

    var a0 = Taps();
    var a1 = Taps();
    var a2 = Taps();
    var a3 = Taps();
    var bias = vec4<f32>(0.0);
    var bias1 = vec4<f32>(0.0);
    var bias2 = vec4<f32>(0.0);
    var bias3 = vec4<f32>(0.0);
    let col_end = min((c + 1u) * p.chunk, p.total);
    for (var col = c * p.chunk; col < col_end; col++) {
        let xb = col % p.n_xb;
        let oz = (col / p.n_xb) % p.od;
        let n = col / (p.n_xb * p.od);
        let iz = i32(oz + kz) - i32(PAD);
        let z_ok = iz >= 0 && iz < i32(p.d);
        let plane4 = ((n * p.cin + ci) * p.d + u32(clamp(iz, 0, i32(p.d) - 1))) * p.h * w4;
        let chunk0 = i32(xb) - i32(PADC);
        let g_col = oz * p.oh * ow4 + xb;
        let g0 = (n * p.cout + co0) * g_plane4 + g_col;
        let g1 = (n * p.cout + co1) * g_plane4 + g_col;
        let g2 = (n * p.cout + co2) * g_plane4 + g_col;
        let g3 = (n * p.cout + co3) * g_plane4 + g_col;
        var r0 = x_row(plane4, z_ok, -i32(PAD), chunk0, w4);
        var r1 = x_row(plane4, z_ok, 1 - i32(PAD), chunk0, w4);
        for (var oy = 0u; oy < p.oh; oy++) {
            let r2 = x_row(plane4, z_ok, i32(oy) + 2 - i32(PAD), chunk0, w4);
            let gv0 = dw_g4[g0 + oy * ow4];
            let gv1 = dw_g4[g1 + oy * ow4];
            let gv2 = dw_g4[g2 + oy * ow4];
            let gv3 = dw_g4[g3 + oy * ow4];
            row_step(&a0, r0, r1, r2, gv0);
            row_step(&a1, r0, r1, r2, gv1);
            row_step(&a2, r0, r1, r2, gv2);
            row_step(&a3, r0, r1, r2, gv3);
            bias += gv0;
            bias1 += gv1;
            bias2 += gv2;
            bias3 += gv3;
            r0 = r1;
            r1 = r2;
        }
    }

    write_block(a0, a1, a2, a3, bias, bias1, bias2, bias3, c, cob, ci, kz);
}

// Chunk c's partial sums of the weight block (cob, ci, kz): 9 taps per
// output channel, and the bias sums in the (ci 0, kz 0) invocations.
fn write_block(a0: Taps, a1: Taps, a2: Taps, a3: Taps, bias: vec4<f32>, bias1: vec4<f32>,
               bias2: vec4<f32>, bias3: vec4<f32>, c: u32, cob: u32, ci: u32, kz: u32) {
    let out = c * p.n_out;
    let n_w = p.cout * p.cin * p.kd * 9u;
    let co = cob * 4u;
    // dw row of (co, ci, kz): ((co * Cin + ci) * KD + kz) * 9.
    let stride = p.cin * p.kd * 9u;
    let first = out + ((co * p.cin + ci) * p.kd + kz) * 9u;
    write_taps(a0, first);
    if co + 1u < p.cout { write_taps(a1, first + stride); }
    if co + 2u < p.cout { write_taps(a2, first + 2u * stride); }
    if co + 3u < p.cout { write_taps(a3, first + 3u * stride); }
    if ci == 0u && kz == 0u {
        partial[out + n_w + co] = sum4(bias);
        if co + 1u < p.cout { partial[out + n_w + co + 1u] = sum4(bias1); }
        if co + 2u < p.cout { partial[out + n_w + co + 2u] = sum4(bias2); }
        if co + 3u < p.cout { partial[out + n_w + co + 3u] = sum4(bias3); }
    }
}

@compute @workgroup_size(WG)
fn sum_partials(ids: FlatIds) {
    // Output chunk c2 sums input chunks c2*chunk .. (c2+1)*chunk - 1.
    let i = flat_id(ids);
    let groups = (p.n_chunks + p.chunk - 1u) / p.chunk;
    if i >= groups * p.n_out {
        return;
    }
    let e = i % p.n_out;
    let c2 = i / p.n_out;
    let end = min((c2 + 1u) * p.chunk, p.n_chunks);
    var acc = 0.0;
    for (var c = c2 * p.chunk; c < end; c++) {
        acc += sum_in[c * p.n_out + e];
    }
    sum_out[c2 * p.n_out + e] = acc;
}

// v2 `dw_rows8` (vs dw_rows3x3, which walks a 4-wide x block of a column
// with 3 aligned vec4 chunks per input row): for width-8 volumes with
// padding 1 (a 3x3 in-plane kernel: ow == 8), one column is the whole row
// (n, z), so n_xb is 1. A y step loads the new input row as one mat2x4 and
// the 4 channels' g rows as four, for twice dw_rows3x3's multiply-adds from
// 5 accesses instead of 7; the tap windows are register picks, as in
// conv3d_rows8.wgsl, and the 9 accumulators per channel sum both halves.
@group(0) @binding(1) var<storage, read> dw_x8: array<mat2x4<f32>>;
@group(0) @binding(2) var<storage, read> dw_g8: array<mat2x4<f32>>;

// Input row iy of the plane whose first row is plane8 (zeros outside).
fn x_row8(plane8: u32, z_ok: bool, iy: i32) -> mat2x4<f32> {
    let ok = z_ok && iy >= 0 && iy < i32(p.h);
    let r = dw_x8[plane8 + u32(clamp(iy, 0, i32(p.h) - 1))];
    let zero = vec4<f32>(0.0);
    return mat2x4<f32>(select(zero, r[0], ok), select(zero, r[1], ok));
}

// The three kx taps of kernel row ky: input x + kx - 1 against g at x.
fn row_taps8(a: ptr<function, Taps>, r: mat2x4<f32>, ky: u32, g: mat2x4<f32>) {
    let lo = r[0];
    let hi = r[1];
    let lo0 = vec4<f32>(0.0, lo.x, lo.y, lo.z);
    let hi0 = vec4<f32>(lo.w, hi.x, hi.y, hi.z);
    let lo2 = vec4<f32>(lo.y, lo.z, lo.w, hi.x);
    let hi2 = vec4<f32>(hi.y, hi.z, hi.w, 0.0);
    (*a)[ky * 3u] += lo0 * g[0] + hi0 * g[1];
    (*a)[ky * 3u + 1u] += lo * g[0] + hi * g[1];
    (*a)[ky * 3u + 2u] += lo2 * g[0] + hi2 * g[1];
}

fn row_step8(a: ptr<function, Taps>, r0: mat2x4<f32>, r1: mat2x4<f32>, r2: mat2x4<f32>,
             g: mat2x4<f32>) {
    row_taps8(a, r0, 0u, g);
    row_taps8(a, r1, 1u, g);
    row_taps8(a, r2, 2u, g);
}

@compute @workgroup_size(WG)
fn dw_rows8(ids: FlatIds) {
    // Weight block (cob, ci, kz) = ids.wid.z; chunk = the flat index.
    let kz = ids.wid.z % p.kd;
    let ci = (ids.wid.z / p.kd) % p.cin;
    let cob = ids.wid.z / (p.kd * p.cin);
    let c = flat_id(ids);
    if c >= p.n_chunks {
        return;
    }
    let g_plane = p.od * p.oh;
    let co0 = min(cob * 4u, p.cout - 1u);
    let co1 = min(cob * 4u + 1u, p.cout - 1u);
    let co2 = min(cob * 4u + 2u, p.cout - 1u);
    let co3 = min(cob * 4u + 3u, p.cout - 1u);

    var a0 = Taps();
    var a1 = Taps();
    var a2 = Taps();
    var a3 = Taps();
    var bias = vec4<f32>(0.0);
    var bias1 = vec4<f32>(0.0);
    var bias2 = vec4<f32>(0.0);
    var bias3 = vec4<f32>(0.0);
    let col_end = min((c + 1u) * p.chunk, p.total);
    for (var col = c * p.chunk; col < col_end; col++) {
        let oz = col % p.od;
        let n = col / p.od;
        let iz = i32(oz + kz) - 1;
        let z_ok = iz >= 0 && iz < i32(p.d);
        let plane8 = ((n * p.cin + ci) * p.d + u32(clamp(iz, 0, i32(p.d) - 1))) * p.h;
        let g_col = oz * p.oh;
        let g0 = (n * p.cout + co0) * g_plane + g_col;
        let g1 = (n * p.cout + co1) * g_plane + g_col;
        let g2 = (n * p.cout + co2) * g_plane + g_col;
        let g3 = (n * p.cout + co3) * g_plane + g_col;
        var r0 = x_row8(plane8, z_ok, -1);
        var r1 = x_row8(plane8, z_ok, 0);
        for (var oy = 0u; oy < p.oh; oy++) {
            let r2 = x_row8(plane8, z_ok, i32(oy) + 1);
            let gv0 = dw_g8[g0 + oy];
            let gv1 = dw_g8[g1 + oy];
            let gv2 = dw_g8[g2 + oy];
            let gv3 = dw_g8[g3 + oy];
            row_step8(&a0, r0, r1, r2, gv0);
            row_step8(&a1, r0, r1, r2, gv1);
            row_step8(&a2, r0, r1, r2, gv2);
            row_step8(&a3, r0, r1, r2, gv3);
            bias += gv0[0] + gv0[1];
            bias1 += gv1[0] + gv1[1];
            bias2 += gv2[0] + gv2[1];
            bias3 += gv3[0] + gv3[1];
            r0 = r1;
            r1 = r2;
        }
    }
    write_block(a0, a1, a2, a3, bias, bias1, bias2, bias3, c, cob, ci, kz);
}
