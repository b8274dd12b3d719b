// 3D convolution, 3x3x3 kernel, padding 1, stride 1, for volumes 8 wide
// (the contact module's 8^3 layer): same math, layouts and Params as
// conv3d.wgsl (weights packed there by pack_weights, a vec4 over 4 output
// channels per tap).
//
// rows8 (vs aligned v2, which computes a 4-wide x block of 2 rows for 8
// channels from 3 vec4 chunks per input row): one invocation computes both
// 4-wide halves of 2 whole output rows, for CB blocks of 4 channels (an
// override constant; the launcher takes 2 where there are two blocks). An
// input row of 8 floats is one mat2x4 load, and the x shifts of the 3 taps
// are register picks: per (ci, kz) the 4 input rows of an output row pair
// cost 4 loads, where aligned needs 12 for half the x positions. On llvmpipe
// an access costs about the same per lane whatever its width
// (docs/performance.md, change 12). 960 x 8^3, 4 -> 8 on llvmpipe: aligned
// 42.7-44.5 ms, rows8 with CB 1 33-36 ms, with CB 2 (32 accumulator vec4s)
// 28 ms. The weights' loads are uniform across lanes (wid.z and the loop
// counters only).

//! include common/conv3d_params.wgsl

// Channel blocks per invocation (1 or 2).
override CB: u32 = 1u;
// 1: the kernel flipped in all three axes, which makes this the input
// gradient of a 3x3x3, padding 1 convolution (dy in, dx out, weights packed
// transposed by conv3d_backward_dx.wgsl's pack_weights_t).
override FLIP: u32 = 0u;

// Packed index of tap (kz, ky, 0) of a 27-tap kernel row; taps kx follow
// at +kx (or -kx, flipped).
fn row_base(w_base: u32, kz: u32, ky: u32) -> u32 {
    let t = (kz * 3u + ky) * 3u;
    if FLIP == 1u {
        return w_base + 26u - t;
    }
    return w_base + t;
}

fn tap_index(w_row: u32, kx: u32) -> u32 {
    if FLIP == 1u {
        return w_row - kx;
    }
    return w_row + kx;
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> rows: array<mat2x4<f32>>;
@group(0) @binding(2) var<storage, read> wp: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y4: array<vec4<f32>>;

// [2 c] = channel c at x 0..3, [2 c + 1] at x 4..7.
alias RowAcc = array<vec4<f32>, 8>;

// Input row iy of plane iz (zeros outside the volume).
fn load_row(plane0: u32, iz: i32, iy: i32) -> mat2x4<f32> {
    let ok = iz >= 0 && iz < i32(p.d) && iy >= 0 && iy < i32(p.h);
    let zc = u32(clamp(iz, 0, i32(p.d) - 1));
    let yc = u32(clamp(iy, 0, i32(p.h) - 1));
    let r = rows[plane0 + zc * p.h + yc];
    let z = vec4<f32>(0.0);
    return mat2x4<f32>(select(z, r[0], ok), select(z, r[1], ok));
}

// The three taps of kernel row `w_row` fed by input row r.
fn row_taps(acc: ptr<function, RowAcc>, r: mat2x4<f32>, w_row: u32) {
    let lo = r[0];
    let hi = r[1];
    // Input x + kx - 1 at the outputs x 0..3 and 4..7.
    let lo0 = vec4<f32>(0.0, lo.x, lo.y, lo.z);
    let hi0 = vec4<f32>(lo.w, hi.x, hi.y, hi.z);
    let lo2 = vec4<f32>(lo.y, lo.z, lo.w, hi.x);
    let hi2 = vec4<f32>(hi.y, hi.z, hi.w, 0.0);
    let w0 = wp[w_row];
    let w1 = wp[tap_index(w_row, 1u)];
    let w2 = wp[tap_index(w_row, 2u)];
    (*acc)[0] += lo0 * w0.x + lo * w1.x + lo2 * w2.x;
    (*acc)[1] += hi0 * w0.x + hi * w1.x + hi2 * w2.x;
    (*acc)[2] += lo0 * w0.y + lo * w1.y + lo2 * w2.y;
    (*acc)[3] += hi0 * w0.y + hi * w1.y + hi2 * w2.y;
    (*acc)[4] += lo0 * w0.z + lo * w1.z + lo2 * w2.z;
    (*acc)[5] += hi0 * w0.z + hi * w1.z + hi2 * w2.z;
    (*acc)[6] += lo0 * w0.w + lo * w1.w + lo2 * w2.w;
    (*acc)[7] += hi0 * w0.w + hi * w1.w + hi2 * w2.w;
}

// Kernel plane kz of one channel block (weights from w_base) over the input
// rows oy - 1 .. oy + 2 (r0..r3): row oy - 1 + j is kernel row j of output
// row oy (acc0) and kernel row j - 1 of output row oy + 1 (acc1).
fn plane_taps(acc0: ptr<function, RowAcc>, acc1: ptr<function, RowAcc>, r0: mat2x4<f32>,
              r1: mat2x4<f32>, r2: mat2x4<f32>, r3: mat2x4<f32>, w_base: u32, kz: u32) {
    let w_row0 = row_base(w_base, kz, 0u);
    let w_row1 = row_base(w_base, kz, 1u);
    let w_row2 = row_base(w_base, kz, 2u);
    row_taps(acc0, r0, w_row0);
    row_taps(acc0, r1, w_row1);
    row_taps(acc0, r2, w_row2);
    row_taps(acc1, r1, w_row0);
    row_taps(acc1, r2, w_row1);
    row_taps(acc1, r3, w_row2);
}

@compute @workgroup_size(64)
fn conv3d_rows8(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let cob = wid.z * CB;
    let cob2 = min(cob + 1u, p.n_cob - 1u);
    let n_yb = (p.oh + 1u) / 2u;
    // Lanes past the end compute on a clamped index and skip the stores, so
    // the weight loads stay uniform (see conv3d_aligned.wgsl).
    let i_raw = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let live = i_raw < p.n * p.od * n_yb;
    let i = min(i_raw, p.n * p.od * n_yb - 1u);
    let oy = (i % n_yb) * 2u;
    let oz = (i / n_yb) % p.od;
    let n = i / (n_yb * p.od);
    var acc0 = RowAcc();
    var acc1 = RowAcc();
    var acc2 = RowAcc();
    var acc3 = RowAcc();
    for (var ci = 0u; ci < p.cin; ci++) {
        let plane0 = (n * p.cin + ci) * p.d * p.h;
        let w_base = (cob * p.cin + ci) * 27u;
        let w_base2 = (cob2 * p.cin + ci) * 27u;
        for (var kz = 0u; kz < 3u; kz++) {
            let iz = i32(oz + kz) - 1;
            let r0 = load_row(plane0, iz, i32(oy) - 1);
            let r1 = load_row(plane0, iz, i32(oy));
            let r2 = load_row(plane0, iz, i32(oy) + 1);
            let r3 = load_row(plane0, iz, i32(oy) + 2);
            plane_taps(&acc0, &acc1, r0, r1, r2, r3, w_base, kz);
            if CB > 1u {
                plane_taps(&acc2, &acc3, r0, r1, r2, r3, w_base2, kz);
            }
        }
    }
    store_rows(acc0, cob, live, n, oz, oy);
    if oy + 1u < p.oh {
        store_rows(acc1, cob, live, n, oz, oy + 1u);
    }
    if CB > 1u && cob + 1u < p.n_cob {
        store_rows(acc2, cob + 1u, live, n, oz, oy);
        if oy + 1u < p.oh {
            store_rows(acc3, cob + 1u, live, n, oz, oy + 1u);
        }
    }
}

// Output row oy of channel block cob (bias and ReLU as the flags say).
fn store_rows(acc: RowAcc, cob: u32, live: bool, n: u32, oz: u32, oy: u32) {
    let use_bias = (p.flags & 1u) != 0u;
    let use_relu = (p.flags & 2u) != 0u;
    for (var j = 0u; j < 4u; j++) {
        let co = cob * 4u + j;
        if co >= p.cout || !live {
            break;
        }
        var lo = acc[2u * j];
        var hi = acc[2u * j + 1u];
        if use_bias {
            lo += vec4<f32>(bias[co]);
            hi += vec4<f32>(bias[co]);
        }
        if use_relu {
            lo = max(lo, vec4<f32>(0.0));
            hi = max(hi, vec4<f32>(0.0));
        }
        let o = (((n * p.cout + co) * p.od + oz) * p.oh + oy) * 2u;
        y4[o] = lo;
        y4[o + 1u] = hi;
    }
}
