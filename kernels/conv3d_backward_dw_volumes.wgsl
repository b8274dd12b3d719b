// Weight and bias gradient of conv3d (math, layouts and Params as in
// conv3d_backward_dw.wgsl) for small volumes at many samples: the contact
// module's 2^3 and 1^3 layers (960 volumes in the small-preset step).
//
// volumes (changes from general's dw_general, which the launcher used for these widths
// because dw_rows3x3 needs widths multiple of 4): measured on llvmpipe,
// 960 volumes, busy 2 cores: 2^3 8->16 132 ms -> see src/autograd/conv3d.rs.
// - One invocation = one kernel tap (ci, kz, ky, kx) for 4 output channels
//   (a vec4 accumulator over co), over a chunk of whole volumes n. general kept one
//   weight element per invocation over chunks of output rows and re-derived
//   (n, z, y) and the row's valid x range for every row.
// - The output voxels where a tap reads inside the input are the same box for
//   every volume: its bounds are computed once, so the walk over a volume is
//   three tight loops with no bounds checks and no work on padding (at 1^3
//   with padding 1 only the centre tap has any voxel; at 2^3 a tap sees 1-8 of
//   the 8).
// - Consecutive invocations are consecutive taps of the same chunk, so a SIMD
//   group of lanes shares the volumes it walks (the g loads of the 4 output
//   channels hit the same cache lines).
// - The bias sums ride along in the invocations of tap 0 of input channel 0.
// Partial sums go to partial[chunk * n_out + e] as in general; the launcher sums
// the chunks in a fixed order (sum_partials of conv3d_backward_dw.wgsl).

//! include common/conv3d_backward_params.wgsl

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> g: array<f32>;
@group(0) @binding(3) var<storage, read_write> partial: array<f32>;

// Output positions o along one axis whose input o + k - P lies in [0, size).
fn valid_range(k: u32, size: u32, out: u32) -> vec2<u32> {
    let lo = u32(max(i32(p.pad) - i32(k), 0));
    let hi = u32(clamp(i32(size + p.pad) - i32(k), 0, i32(out)));
    return vec2<u32>(lo, max(lo, hi));
}

@compute @workgroup_size(64)
fn dw_volumes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let i_raw = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    let taps = p.kd * p.kh * p.kw;
    // Blocks (cob, ci, tap), tap fastest; chunk of volumes slowest. (An early
    // return: no uniform-address loads here to lose.)
    let n_blocks = p.n_blk * p.cin * taps;
    if i_raw >= p.n_chunks * n_blocks {
        return;
    }
    let i = i_raw;
    let blk = i % n_blocks;
    let c = i / n_blocks;
    let tap = blk % taps;
    let ci = (blk / taps) % p.cin;
    let cob = blk / (taps * p.cin);
    let kx = tap % p.kw;
    let ky = (tap / p.kw) % p.kh;
    let kz = tap / (p.kw * p.kh);
    let zr = valid_range(kz, p.d, p.od);
    let yr = valid_range(ky, p.h, p.oh);
    let xr = valid_range(kx, p.w, p.ow);
    let x_vol = p.d * p.h * p.w;
    let g_vol = p.od * p.oh * p.ow;
    // Output channels past Cout read channel Cout-1; their sums are dropped.
    let co0 = cob * 4u;
    let co1 = min(co0 + 1u, p.cout - 1u);
    let co2 = min(co0 + 2u, p.cout - 1u);
    let co3 = min(co0 + 3u, p.cout - 1u);
    // Offset of input voxel (oz+kz-P, oy+ky-P, ox+kx-P) from output voxel
    // (oz, oy, ox)'s index in the input's layout (may be negative).
    let shift = (i32(kz) - i32(p.pad)) * i32(p.h * p.w) + (i32(ky) - i32(p.pad)) * i32(p.w)
        + i32(kx) - i32(p.pad);
    let with_bias = ci == 0u && tap == 0u;

    var acc = vec4<f32>(0.0);
    var bias = vec4<f32>(0.0);
    let n_end = min((c + 1u) * p.chunk, p.n);
    for (var n = c * p.chunk; n < n_end; n++) {
        let xb = i32((n * p.cin + ci) * x_vol) + shift;
        let g0 = (n * p.cout + co0) * g_vol;
        let g1 = (n * p.cout + co1) * g_vol;
        let g2 = (n * p.cout + co2) * g_vol;
        let g3 = (n * p.cout + co3) * g_vol;
        for (var oz = zr.x; oz < zr.y; oz++) {
            for (var oy = yr.x; oy < yr.y; oy++) {
                let orow = (oz * p.oh + oy) * p.ow;
                let irow = xb + i32((oz * p.h + oy) * p.w);
                for (var ox = xr.x; ox < xr.y; ox++) {
                    let o = orow + ox;
                    let gv = vec4<f32>(g[g0 + o], g[g1 + o], g[g2 + o], g[g3 + o]);
                    acc += gv * x[u32(irow + i32(ox))];
                }
            }
        }
        if with_bias {
            for (var o = 0u; o < g_vol; o++) {
                bias += vec4<f32>(g[g0 + o], g[g1 + o], g[g2 + o], g[g3 + o]);
            }
        }
    }

    let out = c * p.n_out;
    // dw[co, ci, tap] at ((co * Cin + ci) * taps + tap).
    let stride = p.cin * taps;
    let first = out + (co0 * p.cin + ci) * taps + tap;
    partial[first] = acc.x;
    if co0 + 1u < p.cout { partial[first + stride] = acc.y; }
    if co0 + 2u < p.cout { partial[first + 2u * stride] = acc.z; }
    if co0 + 3u < p.cout { partial[first + 3u * stride] = acc.w; }
    if with_bias {
        let b = out + p.cout * stride + co0;
        partial[b] = bias.x;
        if co0 + 1u < p.cout { partial[b + 1u] = bias.y; }
        if co0 + 2u < p.cout { partial[b + 2u] = bias.z; }
        if co0 + 3u < p.cout { partial[b + 3u] = bias.w; }
    }
}
