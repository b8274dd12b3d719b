// 3D convolution, zero padding P on all sides, stride (SD, SH, SW) (1 except
// in conv3d_strided), PyTorch layouts:
//   x [N, Cin, D, H, W], w [Cout, Cin, KD, KH, KW], bias [Cout],
//   y [N, Cout, OD, OH, OW] with OD = (D + 2P - KD) / SD + 1 (likewise OH, OW),
//   y = relu?(bias + sum_{ci,kz,ky,kx} w[co,ci,kz,ky,kx]
//                    * x[n,ci,z*SD+kz-P,y*SH+ky-P,x*SW+kx-P]).
//
// general (this file), two entry points:
// - pack_weights: w -> wp[(cob * Cin + ci) * KD*KH*KW + tap] = vec4 of the weights
//   of output channels 4*cob .. 4*cob+3 (zero past Cout). The inner loop then reads
//   four channels' weights with one vec4 load. The packed block is tiny (a few KB)
//   and is repacked on every forward.
// - conv3d_x4c4: one invocation = 4 consecutive outputs along x times 4 output
//   channels (16 accumulators, one vec4 over x per channel). Along a kernel row the
//   4-wide input window slides by one element per tap, so a row costs KW + 3 input
//   loads instead of 4*KW, and each input value feeds 4 channels. The hot case of
//   the model (1 -> 4 channels over many 16^3 volumes) is one channel block.
//   The channel block is the workgroup's z index and the tap loops have uniform
//   bounds (out-of-volume rows are masked, not skipped), so every weight address is
//   uniform across the workgroup: GPUs broadcast such loads. (llvmpipe 25 does not:
//   its generated code still loads per lane with a bounds check; in the VQ kernel,
//   swapping which operand is workgroup-uniform measured the same.) No workgroup
//   memory, no barriers (both slow on lavapipe).
// - conv3d_strided: the same blocking (4 x outputs times 4 output channels)
//   for any stride: the 4 outputs read inputs SW apart, so the window cannot
//   slide and each tap loads 4 values. The launcher uses it whenever a stride
//   is not 1; the stride-1 paths above and in the other files are unchanged.

//! include common/conv3d_params.wgsl

@group(0) @binding(0) var<uniform> p: Params;

// pack_weights bindings
@group(0) @binding(1) var<storage, read> w_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> w_packed: array<vec4<f32>>;

// conv3d_x4c4 bindings
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> wp: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn pack_weights(@builtin(global_invocation_id) gid: vec3<u32>) {
    let taps = p.kd * p.kh * p.kw;
    let i = gid.x; // over n_cob * Cin * taps
    if i >= p.n_cob * p.cin * taps {
        return;
    }
    let tap = i % taps;
    let ci = (i / taps) % p.cin;
    let cob = i / (taps * p.cin);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < 4u; j++) {
        let co = cob * 4u + j;
        if co < p.cout {
            v[j] = w_in[(co * p.cin + ci) * taps + tap];
        }
    }
    w_packed[i] = v;
}

// x at (row, ix), zero outside the row or when the row itself is outside.
fn load_x(row: u32, ix: i32, row_ok: bool) -> f32 {
    let inside = row_ok && ix >= 0 && ix < i32(p.w);
    let v = x[row + u32(clamp(ix, 0, i32(p.w) - 1))];
    return select(0.0, v, inside);
}

@compute @workgroup_size(64)
fn conv3d_x4c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let cob = wid.z;
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= p.n * p.od * p.oh * p.n_xb {
        return;
    }
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let oy = r % p.oh;
    r = r / p.oh;
    let oz = r % p.od;
    let n = r / p.od;
    let ox0 = xb * 4u;
    let iz0 = i32(oz) - i32(p.pad);
    let iy0 = i32(oy) - i32(p.pad);
    let ix0 = i32(ox0) - i32(p.pad);
    let taps = p.kd * p.kh * p.kw;

    // acc_j: output channel 4*cob + j at x = ox0 .. ox0+3.
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let x_base = (n * p.cin + ci) * p.d * p.h * p.w;
        let w_base = (cob * p.cin + ci) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let iz = iz0 + i32(kz);
            let z_ok = iz >= 0 && iz < i32(p.d);
            let zc = u32(clamp(iz, 0, i32(p.d) - 1));
            for (var ky = 0u; ky < p.kh; ky++) {
                let iy = iy0 + i32(ky);
                let row_ok = z_ok && iy >= 0 && iy < i32(p.h);
                let row = x_base + (zc * p.h + u32(clamp(iy, 0, i32(p.h) - 1))) * p.w;
                let w_row = w_base + (kz * p.kh + ky) * p.kw;
                var win = vec4<f32>(load_x(row, ix0, row_ok), load_x(row, ix0 + 1, row_ok),
                                    load_x(row, ix0 + 2, row_ok), load_x(row, ix0 + 3, row_ok));
                var wv = wp[w_row];
                acc0 += win * wv.x;
                acc1 += win * wv.y;
                acc2 += win * wv.z;
                acc3 += win * wv.w;
                for (var kx = 1u; kx < p.kw; kx++) {
                    win = vec4<f32>(win.yzw, load_x(row, ix0 + i32(kx) + 3, row_ok));
                    wv = wp[w_row + kx];
                    acc0 += win * wv.x;
                    acc1 += win * wv.y;
                    acc2 += win * wv.z;
                    acc3 += win * wv.w;
                }
            }
        }
    }

    store_block(n, oz, oy, ox0, cob, array<vec4<f32>, 4>(acc0, acc1, acc2, acc3));
}

// Writes the 4 x outputs (from ox0) of output channels 4*cob .. 4*cob+3 at
// (n, oz, oy), adding the bias and applying the ReLU as the flags say.
fn store_block(n: u32, oz: u32, oy: u32, ox0: u32, cob: u32, acc: array<vec4<f32>, 4>) {
    var accs = acc;
    let out_plane = p.od * p.oh * p.ow;
    let out_row = (oz * p.oh + oy) * p.ow + ox0;
    let use_bias = (p.flags & 1u) != 0u;
    let use_relu = (p.flags & 2u) != 0u;
    for (var j = 0u; j < 4u; j++) {
        let co = cob * 4u + j;
        if co >= p.cout {
            break;
        }
        var v = accs[j];
        if use_bias {
            v += vec4<f32>(bias[co]);
        }
        if use_relu {
            v = max(v, vec4<f32>(0.0));
        }
        let base = (n * p.cout + co) * out_plane + out_row;
        for (var t = 0u; t < 4u; t++) {
            if ox0 + t < p.ow {
                y[base + t] = v[t];
            }
        }
    }
}

@compute @workgroup_size(64)
fn conv3d_strided(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let cob = wid.z;
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if i >= p.n * p.od * p.oh * p.n_xb {
        return;
    }
    let xb = i % p.n_xb;
    var r = i / p.n_xb;
    let oy = r % p.oh;
    r = r / p.oh;
    let oz = r % p.od;
    let n = r / p.od;
    let ox0 = xb * 4u;
    let iz0 = i32(oz * p.sd) - i32(p.pad);
    let iy0 = i32(oy * p.sh) - i32(p.pad);
    let ix0 = i32(ox0 * p.sw) - i32(p.pad);
    let sw = i32(p.sw);
    let taps = p.kd * p.kh * p.kw;

    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.cin; ci++) {
        let x_base = (n * p.cin + ci) * p.d * p.h * p.w;
        let w_base = (cob * p.cin + ci) * taps;
        for (var kz = 0u; kz < p.kd; kz++) {
            let iz = iz0 + i32(kz);
            let z_ok = iz >= 0 && iz < i32(p.d);
            let zc = u32(clamp(iz, 0, i32(p.d) - 1));
            for (var ky = 0u; ky < p.kh; ky++) {
                let iy = iy0 + i32(ky);
                let row_ok = z_ok && iy >= 0 && iy < i32(p.h);
                let row = x_base + (zc * p.h + u32(clamp(iy, 0, i32(p.h) - 1))) * p.w;
                let w_row = w_base + (kz * p.kh + ky) * p.kw;
                for (var kx = 0u; kx < p.kw; kx++) {
                    let ix = ix0 + i32(kx);
                    let win = vec4<f32>(load_x(row, ix, row_ok), load_x(row, ix + sw, row_ok),
                                        load_x(row, ix + 2 * sw, row_ok), load_x(row, ix + 3 * sw, row_ok));
                    let wv = wp[w_row + kx];
                    acc0 += win * wv.x;
                    acc1 += win * wv.y;
                    acc2 += win * wv.z;
                    acc3 += win * wv.w;
                }
            }
        }
    }
    store_block(n, oz, oy, ox0, cob, array<vec4<f32>, 4>(acc0, acc1, acc2, acc3));
}
