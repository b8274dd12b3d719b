// 3D convolution, stride 1, zero padding: same math, layouts and Params as
// conv3d.wgsl (weights packed there by pack_weights), for rows whose input and
// output widths are multiples of 4 (the model's 16^3, 8^3 and 4^3 volumes).
//
// aligned (changes from general's conv3d_x4c4), measured on llvmpipe at 480 x 16^3,
// 1 -> 4 channels, in CPU time per call: general 135 ms, +vec4 chunks 120 ms,
// +unrolled taps 101 ms, +two rows 89 ms.
// - Input rows are read as aligned vec4 chunks: the KW + 3 inputs a 4-wide
//   output block needs along x come from NC (usually 2-3) vec4 loads instead of
//   KW + 3 scalar loads, with no per-element edge checks (a chunk is wholly
//   inside or outside the row when W % 4 == 0). Outputs are stored as vec4.
// - KW and PAD are override constants; the tap and chunk loops are written out
//   with guards on them, which fold away at pipeline creation. (A `for` loop,
//   even with a constant trip count, keeps naga's loop-bounding counter, and
//   every accumulator update inside it becomes a masked blend on llvmpipe.)
//   One pipeline per (KW, PAD); KW <= 10.
// - Each invocation computes two output rows (y, y+1): an input row loaded once
//   feeds both (ky for row y, ky-1 for row y+1), and each weight is loaded once
//   for both. Per 3x3 kernel plane that is 4 row loads instead of 6. Unrolling
//   the kz/ky loops as well was slower (register spills).
// - CB (an override constant, 1 or 2) is the number of 4-channel output
//   blocks per invocation. v2 (CB = 2, vs v1's one block): every input row
//   loaded feeds 8 output channels instead of 4, halving the input loads per
//   multiply-add, at 16 accumulator vec4s. The weights' loads are uniform
//   (wid.z and the loop counters only), which llvmpipe serves with one
//   scalar load. 960 x 8^3, 4 -> 8 on llvmpipe: see src/ops/conv3d.rs.

//! include common/conv3d_params.wgsl

override KW: u32 = 3u;
override PAD: u32 = 1u;
override CB: u32 = 1u;
// The window of output block xb starts at input x = 4*xb - PAD, which is
// element OFF of chunk xb - PADC; it spans NC chunks.
override PADC: u32 = (PAD + 3u) / 4u;
override OFF: u32 = 4u * PADC - PAD;
override NC: u32 = (OFF + KW + 2u) / 4u + 1u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wp: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y4: array<vec4<f32>>;

alias Chunks = array<vec4<f32>, 4>;
// Accumulators of one output row: [j] = output channel 4*cob + j at x..x+3.
alias Acc = array<vec4<f32>, 4>;

// Element e of the concatenated chunks (e is a constant once inlined).
fn pick(c: Chunks, e: u32) -> f32 {
    return c[e / 4u][e % 4u];
}

fn window(c: Chunks, kx: u32) -> vec4<f32> {
    let s = OFF + kx;
    return vec4<f32>(pick(c, s), pick(c, s + 1u), pick(c, s + 2u), pick(c, s + 3u));
}

fn load_chunk(row4: u32, ch: i32, w4: u32, row_ok: bool) -> vec4<f32> {
    let ok = row_ok && ch >= 0 && ch < i32(w4);
    let v = x4[row4 + u32(clamp(ch, 0, i32(w4) - 1))];
    return select(vec4<f32>(0.0), v, ok);
}

// The NC chunks of input row iy of plane zc (zeros outside the volume).
fn load_row(x_base4: u32, zc: u32, z_ok: bool, iy: i32, chunk0: i32, w4: u32) -> Chunks {
    let row_ok = z_ok && iy >= 0 && iy < i32(p.h);
    let row4 = x_base4 + (zc * p.h + u32(clamp(iy, 0, i32(p.h) - 1))) * w4;
    var c = Chunks();
    c[0] = load_chunk(row4, chunk0, w4, row_ok);
    if NC > 1u { c[1] = load_chunk(row4, chunk0 + 1, w4, row_ok); }
    if NC > 2u { c[2] = load_chunk(row4, chunk0 + 2, w4, row_ok); }
    if NC > 3u { c[3] = load_chunk(row4, chunk0 + 3, w4, row_ok); }
    return c;
}

// Tap kx of weight row w_row: row0 <- input row c0, row1 <- input row c1.
fn tap(a0: ptr<function, Acc>, a1: ptr<function, Acc>, c0: ptr<function, Chunks>,
       c1: ptr<function, Chunks>, w_row: u32, kx: u32) {
    let win0 = window(*c0, kx);
    let win1 = window(*c1, kx);
    let wv = wp[w_row + kx];
    (*a0)[0] += win0 * wv.x;
    (*a0)[1] += win0 * wv.y;
    (*a0)[2] += win0 * wv.z;
    (*a0)[3] += win0 * wv.w;
    (*a1)[0] += win1 * wv.x;
    (*a1)[1] += win1 * wv.y;
    (*a1)[2] += win1 * wv.z;
    (*a1)[3] += win1 * wv.w;
}

// The KW taps of one kernel row, unrolled.
fn row_taps(a0: ptr<function, Acc>, a1: ptr<function, Acc>, c0: ptr<function, Chunks>,
            c1: ptr<function, Chunks>, w_row: u32) {
    tap(a0, a1, c0, c1, w_row, 0u);
    if KW > 1u { tap(a0, a1, c0, c1, w_row, 1u); }
    if KW > 2u { tap(a0, a1, c0, c1, w_row, 2u); }
    if KW > 3u { tap(a0, a1, c0, c1, w_row, 3u); }
    if KW > 4u { tap(a0, a1, c0, c1, w_row, 4u); }
    if KW > 5u { tap(a0, a1, c0, c1, w_row, 5u); }
    if KW > 6u { tap(a0, a1, c0, c1, w_row, 6u); }
    if KW > 7u { tap(a0, a1, c0, c1, w_row, 7u); }
    if KW > 8u { tap(a0, a1, c0, c1, w_row, 8u); }
    if KW > 9u { tap(a0, a1, c0, c1, w_row, 9u); }
}

@compute @workgroup_size(64)
fn conv3d_aligned(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    // This invocation's channel blocks: cob and (CB = 2) cob2, clamped to
    // the last block, whose stores are then skipped.
    let cob = wid.z * CB;
    let cob2 = min(cob + 1u, p.n_cob - 1u);
    let n_yb = (p.oh + 1u) / 2u;
    // Lanes past the end compute on a clamped index and skip the stores: an
    // early `return` would make llvmpipe gather the uniform weight loads
    // per lane (aligned measured 212 -> 112 ms at 960 x 16^3 1 -> 4 without it).
    let i_raw = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let live = i_raw < p.n * p.od * n_yb * p.n_xb;
    let i = min(i_raw, p.n * p.od * n_yb * p.n_xb - 1u);
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let oy = (r % n_yb) * 2u;
    r = r / n_yb;
    let oz = r % p.od;
    let n = r / p.od;
    let iz0 = i32(oz) - i32(p.pad);
    let iy0 = i32(oy) - i32(p.pad);
    let w4 = p.w / 4u;
    let chunk0 = i32(xb) - i32(PADC);
    let taps = p.kd * p.kh * KW;

    var acc0 = Acc();
    var acc1 = Acc();
    var acc2 = Acc();
    var acc3 = Acc();
    for (var ci = 0u; ci < p.cin; ci++) {
        let x_base4 = (n * p.cin + ci) * p.d * p.h * w4;
        let w_base = (cob * p.cin + ci) * taps;
        let w_base2 = (cob2 * p.cin + ci) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let iz = iz0 + i32(kz);
            let z_ok = iz >= 0 && iz < i32(p.d);
            let zc = u32(clamp(iz, 0, i32(p.d) - 1));
            var cur = load_row(x_base4, zc, z_ok, iy0, chunk0, w4);
            for (var ky = 0u; ky < p.kh; ky++) {
                var next = load_row(x_base4, zc, z_ok, iy0 + i32(ky) + 1, chunk0, w4);
                let w_row = w_base + (kz * p.kh + ky) * KW;
                row_taps(&acc0, &acc1, &cur, &next, w_row);
                if CB > 1u {
                    row_taps(&acc2, &acc3, &cur, &next, w_base2 + (kz * p.kh + ky) * KW);
                }
                cur = next;
            }
        }
    }

    let ow4 = p.ow / 4u;
    let out_plane4 = p.od * p.oh * ow4;
    let out_row4 = (oz * p.oh + oy) * ow4 + xb;
    store_block(acc0, acc1, cob, live, n, out_plane4, out_row4, oy, ow4);
    if CB > 1u && cob + 1u < p.n_cob {
        store_block(acc2, acc3, cob + 1u, live, n, out_plane4, out_row4, oy, ow4);
    }
}

// Rows oy and oy + 1 of channel block cob (bias and ReLU as the flags say).
fn store_block(acc0: Acc, acc1: Acc, cob: u32, live: bool, n: u32, out_plane4: u32,
               out_row4: u32, oy: u32, ow4: u32) {
    let use_bias = (p.flags & 1u) != 0u;
    let use_relu = (p.flags & 2u) != 0u;
    let second_row = oy + 1u < p.oh;
    for (var j = 0u; j < 4u; j++) {
        let co = cob * 4u + j;
        if co >= p.cout || !live {
            break;
        }
        var v0 = acc0[j];
        var v1 = acc1[j];
        if use_bias {
            v0 += vec4<f32>(bias[co]);
            v1 += vec4<f32>(bias[co]);
        }
        if use_relu {
            v0 = max(v0, vec4<f32>(0.0));
            v1 = max(v1, vec4<f32>(0.0));
        }
        let o = (n * p.cout + co) * out_plane4 + out_row4;
        y4[o] = v0;
        if second_row {
            y4[o + ow4] = v1;
        }
    }
}
