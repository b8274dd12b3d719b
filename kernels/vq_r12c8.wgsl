// VQ distances, r12c8 for CPU adapters (llvmpipe): same math, Params and bindings
// as distances_r4c4_vec4 in vq.wgsl (which also holds sq_norms and argmin_rows).
//
// r12c8 (change from r4c4's 4 rows x 4 codes): one invocation = 12 rows x 8 codes,
// 96 dot products over D in registers. On llvmpipe every per-lane load is a
// bounds-checked scalar load, so loads per multiply-add is what counts: 20 vec4
// loads per 384 multiply-adds instead of 8 per 64. Written out without loops
// over rows or codes: a loop would keep naga's bounding counter and turn each
// accumulator update into a masked blend. Measured at N=960, K=512, D=512 in
// CPU time: 4x4 84 ms, 8x8 66 ms, 12x8 63 ms, 16x8 101 ms and 8x16 96 ms
// (spills). Needs D % 4 == 0. Too few invocations for a GPU: GPUs keep r4c4.
// The pipeline takes ~3 s to compile on llvmpipe (once: Mesa caches it on disk).

//! include common/vq_params.wgsl
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> c4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> x_norms: array<f32>;
@group(0) @binding(4) var<storage, read> c_norms: array<f32>;
@group(0) @binding(5) var<storage, read_write> dist: array<f32>;

// The 8 code vectors of one step along D.
struct Codes {
    c0: vec4<f32>,
    c1: vec4<f32>,
    c2: vec4<f32>,
    c3: vec4<f32>,
    c4: vec4<f32>,
    c5: vec4<f32>,
    c6: vec4<f32>,
    c7: vec4<f32>,
}

// Dot products of one row with the 8 codes: codes 0-3 in .lo, 4-7 in .hi.
struct RowAcc {
    lo: vec4<f32>,
    hi: vec4<f32>,
}

fn step(a: RowAcc, xv: vec4<f32>, c: Codes) -> RowAcc {
    return RowAcc(
        a.lo + vec4<f32>(dot(xv, c.c0), dot(xv, c.c1), dot(xv, c.c2), dot(xv, c.c3)),
        a.hi + vec4<f32>(dot(xv, c.c4), dot(xv, c.c5), dot(xv, c.c6), dot(xv, c.c7)),
    );
}

fn store_row(a: RowAcc, r: u32, k0: u32) {
    if r >= p.n {
        return;
    }
    let xn = x_norms[r];
    var v = array<f32, 8>(a.lo.x, a.lo.y, a.lo.z, a.lo.w, a.hi.x, a.hi.y, a.hi.z, a.hi.w);
    for (var j = 0u; j < 8u; j++) {
        let kk = k0 + j;
        if kk < p.k {
            dist[r * p.k + kk] = max(xn - 2.0 * v[j] + c_norms[kk], 0.0);
        }
    }
}

// Offset (in vec4) of row r, clamped to the last row: rows past the end are
// computed on a copy and dropped.
fn x_off(r: u32, d4: u32) -> u32 {
    return min(r, p.n - 1u) * d4;
}

fn c_off(kk: u32, d4: u32) -> u32 {
    return min(kk, p.k - 1u) * d4;
}

@compute @workgroup_size(64)
fn distances_r12c8_vec4(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>) {
    // Row block: the workgroup's y/z; code block: the lane.
    let r0 = (wid.y + wid.z * nwg.y) * 12u;
    let k0 = (wid.x * 64u + lid.x) * 8u;
    if r0 >= p.n || k0 >= p.k {
        return;
    }
    let d4 = p.d / 4u;
    let xo0 = x_off(r0 + 0u, d4);
    let xo1 = x_off(r0 + 1u, d4);
    let xo2 = x_off(r0 + 2u, d4);
    let xo3 = x_off(r0 + 3u, d4);
    let xo4 = x_off(r0 + 4u, d4);
    let xo5 = x_off(r0 + 5u, d4);
    let xo6 = x_off(r0 + 6u, d4);
    let xo7 = x_off(r0 + 7u, d4);
    let xo8 = x_off(r0 + 8u, d4);
    let xo9 = x_off(r0 + 9u, d4);
    let xo10 = x_off(r0 + 10u, d4);
    let xo11 = x_off(r0 + 11u, d4);
    let co0 = c_off(k0 + 0u, d4);
    let co1 = c_off(k0 + 1u, d4);
    let co2 = c_off(k0 + 2u, d4);
    let co3 = c_off(k0 + 3u, d4);
    let co4 = c_off(k0 + 4u, d4);
    let co5 = c_off(k0 + 5u, d4);
    let co6 = c_off(k0 + 6u, d4);
    let co7 = c_off(k0 + 7u, d4);
    let zero = RowAcc(vec4<f32>(0.0), vec4<f32>(0.0));
    var a0 = zero;
    var a1 = zero;
    var a2 = zero;
    var a3 = zero;
    var a4 = zero;
    var a5 = zero;
    var a6 = zero;
    var a7 = zero;
    var a8 = zero;
    var a9 = zero;
    var a10 = zero;
    var a11 = zero;
    for (var t = 0u; t < d4; t++) {
        let c = Codes(c4[co0 + t], c4[co1 + t], c4[co2 + t], c4[co3 + t],
                      c4[co4 + t], c4[co5 + t], c4[co6 + t], c4[co7 + t]);
        a0 = step(a0, x4[xo0 + t], c);
        a1 = step(a1, x4[xo1 + t], c);
        a2 = step(a2, x4[xo2 + t], c);
        a3 = step(a3, x4[xo3 + t], c);
        a4 = step(a4, x4[xo4 + t], c);
        a5 = step(a5, x4[xo5 + t], c);
        a6 = step(a6, x4[xo6 + t], c);
        a7 = step(a7, x4[xo7 + t], c);
        a8 = step(a8, x4[xo8 + t], c);
        a9 = step(a9, x4[xo9 + t], c);
        a10 = step(a10, x4[xo10 + t], c);
        a11 = step(a11, x4[xo11 + t], c);
    }
    // One copy of the store code, in a loop with a runtime trip count: twelve
    // written-out row stores (96 guarded per-lane scatters) tripled the
    // llvmpipe compile time.
    var acc = array<RowAcc, 12>(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11);
    let rows = min(12u, p.n - r0);
    for (var i = 0u; i < rows; i++) {
        store_row(acc[i], r0 + i, k0);
    }
}
