// Fused scaled-dot-product attention, forward:
//   out[b, i] = sum_j softmax_j(scale * q[b, i] . k[b, j] + mask[i, j]) v[b, j]
//   lse[b, i] = log sum_j exp(scale * q[b, i] . k[b, j] + mask[i, j])
// with an online softmax over the keys: one pass over K/V, the running max m,
// the running sum l and the output accumulator stay in registers, and no
// Tq x Tk matrix is ever written. lse is what a backward needs to rebuild
// the probabilities one K/V block at a time.
//
// Masks are additive (any value; -inf masks a key out). A row whose every
// score is -inf has no distribution: it gets out = 0 and lse = +inf (so that
// a backward's exp(s - lse) is 0 there, as FlashAttention does). Running
// maxima start at -FLT_MAX rather than -inf, so a -inf score never meets a
// -inf maximum (exp(-inf - -inf) would be NaN).
//
// Keys go in blocks of 4: one max update and one rescale of the accumulator
// per block instead of per key (5 exps per 4 keys instead of 8).
//
// Head dims (up to 512) are uniforms on lavapipe: with constant bounds
// LLVM unrolled the vec4 loops fully, and a cold lavapipe compile took
// 2-14 s per (variant, d, dv) at d <= 128 (tiled: 14 s); with uniform
// bounds one pipeline per variant and alignment serves every shape and
// compiles in ~1-2 s, at the same speed for the subgroup variant (measured
// at d = 64, 128). GPUs get them as override constants D4C, DV4C instead. q, k and v are read as vec4 views: when
// d % 4 == 0 and dv % 4 == 0 (ALIGNED) rows start on a vec4, else a chunk
// is shifted out of two neighbouring vec4s.
//
// v1 `attention_lanes`: one invocation per query row, K and V read straight
//   from storage. All invocations of a workgroup share one (batch, head), so
//   their K/V addresses are uniform: llvmpipe loads each K/V element once per
//   8-lane vector and needs no barrier. The fallback of CPU adapters without
//   a fixed subgroup size.
// v2 `attention_tiled`: one invocation per query row as v1, but the
//   workgroup first stages tile_keys keys and values in workgroup memory,
//   read by all rows of the workgroup (WG rows share every K/V load). The
//   tile is one array of TILE_VEC4 vec4s laid out per shape (tile_keys =
//   16 at d = dv <= 128, 4 at d = dv = 512). The GPU variant.

struct Params {
    // batch * heads
    bh: u32,
    tq: u32,
    tk: u32,
    // workgroups per (batch, head): ceil(tq / WG)
    tiles: u32,
    scale: f32,
    has_mask: u32,
    // consecutive (batch, head) slices that share one mask matrix
    mask_div: u32,
    // head dims of q/k and of v/out (at most 4 * MAX_D4 = 512), and in vec4s
    d: u32,
    dv: u32,
    d4: u32,
    dv4: u32,
    // v2: keys per workgroup-memory tile (a multiple of 4)
    tile_keys: u32,
}

// d % 4 == 0 and dv % 4 == 0: rows start on a vec4, loads are plain vec4s.
override ALIGNED: bool = true;
// Invocations (= query rows) per workgroup.
override WG: u32 = 8u;
// vec4s of the v2 workgroup tile (K and V rows of tile_keys keys).
override TILE_VEC4: u32 = 1024u;

const MAX_D4: u32 = 128u;
const FLT_MAX: f32 = 3.4028235e38;

@group(0) @binding(0) var<uniform> p: Params;

// Head dims in vec4s as override constants, 0 = from the uniforms. GPUs
// get pipelines per shape (their compilers unroll the loops and keep qs and
// the accumulators in registers; dynamically indexed private arrays live in
// local memory there); lavapipe keeps 0 (one pipeline for every shape).
override D4C: u32 = 0u;
override DV4C: u32 = 0u;

fn nd4() -> u32 {
    return select(p.d4, D4C, D4C != 0u);
}

fn ndv4() -> u32 {
    return select(p.dv4, DV4C, DV4C != 0u);
}

@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read_write> lse: array<f32>;
// A one-element dummy when has_mask = 0.
@group(0) @binding(6) var<storage, read> mask: array<f32>;

// The scaled query row and the output accumulator of this invocation.
var<private> qs: array<vec4<f32>, MAX_D4>;
var<private> acc: array<vec4<f32>, MAX_D4>;
// Running max and sum of exp(score - m) of the online softmax.
var<private> m: f32;
var<private> l: f32;

// Elements 0..3 of the 8 in a, b starting at sh, zero from `left` on.
fn funnel(a: vec4<f32>, b: vec4<f32>, sh: u32, left: u32) -> vec4<f32> {
    var r = select(a, vec4<f32>(a.yzw, b.x), sh == 1u);
    r = select(r, vec4<f32>(a.zw, b.xy), sh == 2u);
    r = select(r, vec4<f32>(a.w, b.xyz), sh == 3u);
    return select(vec4<f32>(0.0), r, vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(left));
}

// vec4 `i` of row `r` of q or k (width d) or v (width dv), zero past the
// row end. Unaligned rows take two vec4s and shift.
fn load_q(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return q[r * nd4() + i];
    }
    let e = r * p.d + 4u * i;
    return funnel(q[e / 4u], q[min(e / 4u + 1u, arrayLength(&q) - 1u)], e % 4u, p.d - 4u * i);
}

fn load_k(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return k[r * nd4() + i];
    }
    let e = r * p.d + 4u * i;
    return funnel(k[e / 4u], k[min(e / 4u + 1u, arrayLength(&k) - 1u)], e % 4u, p.d - 4u * i);
}

fn load_v(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return v[r * ndv4() + i];
    }
    let e = r * p.dv + 4u * i;
    return funnel(v[e / 4u], v[min(e / 4u + 1u, arrayLength(&v) - 1u)], e % 4u, p.dv - 4u * i);
}

// Elements e..e+3 of out, those of the row's `left` remaining ones
// (unconditional stores when aligned: llvmpipe runs the bounded loop as
// per-element branches, ~20% of the kernel at d = 512).
fn store_out(e: u32, a: vec4<f32>, left: u32) {
    if ALIGNED {
        out[e] = a.x;
        out[e + 1u] = a.y;
        out[e + 2u] = a.z;
        out[e + 3u] = a.w;
        return;
    }
    for (var c = 0u; c < min(left, 4u); c++) {
        out[e + c] = a[c];
    }
}

fn start_row(b: u32, row: u32) {
    for (var i = 0u; i < nd4(); i++) {
        qs[i] = load_q(b * p.tq + row, i) * p.scale;
    }
    for (var i = 0u; i < ndv4(); i++) {
        acc[i] = vec4<f32>(0.0);
    }
    m = -FLT_MAX;
    l = 0.0;
}

fn mask_at(b: u32, row: u32, j: u32) -> f32 {
    if p.has_mask == 0u {
        return 0.0;
    }
    return mask[((b / p.mask_div) * p.tq + row) * p.tk + j];
}

// Scores of keys j0..j0+3 (valid where `valid`, else -FLT_MAX) -> the
// probabilities p_c = exp(s_c - m_new) after updating m and l and rescaling
// acc; invalid keys get p = 0.
fn online_update(s_in: vec4<f32>, valid: vec4<bool>) -> vec4<f32> {
    let s = select(vec4<f32>(-FLT_MAX), s_in, valid);
    let m_new = max(m, max(max(s.x, s.y), max(s.z, s.w)));
    let corr = exp(m - m_new);
    let pr = select(vec4<f32>(0.0), exp(s - m_new), valid);
    l = l * corr + ((pr.x + pr.y) + (pr.z + pr.w));
    m = m_new;
    for (var i = 0u; i < ndv4(); i++) {
        acc[i] *= corr;
    }
    return pr;
}

fn finish_row(b: u32, row: u32) {
    let r = b * p.tq + row;
    // l == 0: every score was -inf (see the header).
    let dead = l == 0.0;
    let inv = select(1.0 / l, 0.0, dead);
    lse[r] = select(m + log(l), bitcast<f32>(0x7f800000u), dead);
    for (var i = 0u; i < ndv4(); i++) {
        store_out(r * p.dv + 4u * i, acc[i] * inv, p.dv - 4u * i);
    }
}

@compute @workgroup_size(WG)
fn attention_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let flat = wid.x + wid.y * nwg.x;
    let b = flat / p.tiles;
    let row = (flat % p.tiles) * WG + lid.x;
    if b >= p.bh || row >= p.tq {
        return;
    }
    start_row(b, row);
    let kbase = b * p.tk;
    for (var j0 = 0u; j0 < p.tk; j0 += 4u) {
        // Keys past the end are clamped to the last one (valid memory) and
        // dropped by `valid`.
        let jv = vec4<u32>(j0, j0 + 1u, j0 + 2u, j0 + 3u);
        let j = min(jv, vec4<u32>(p.tk - 1u));
        let valid = jv < vec4<u32>(p.tk);
        let kr = vec4<u32>(kbase) + j;
        var s = vec4<f32>(0.0);
        for (var i = 0u; i < nd4(); i++) {
            let qi = qs[i];
            s += vec4<f32>(dot(qi, load_k(kr.x, i)), dot(qi, load_k(kr.y, i)),
                           dot(qi, load_k(kr.z, i)), dot(qi, load_k(kr.w, i)));
        }
        s += vec4<f32>(mask_at(b, row, j.x), mask_at(b, row, j.y),
                       mask_at(b, row, j.z), mask_at(b, row, j.w));
        let pr = online_update(s, valid);
        for (var i = 0u; i < ndv4(); i++) {
            acc[i] += pr.x * load_v(kr.x, i) + pr.y * load_v(kr.y, i)
                    + pr.z * load_v(kr.z, i) + pr.w * load_v(kr.w, i);
        }
    }
    finish_row(b, row);
}

// v2 tile: the K rows of tile_keys keys (d4 vec4s each), then their V rows
// (dv4 each), zero past tk.
var<workgroup> kv_tile: array<vec4<f32>, TILE_VEC4>;

@compute @workgroup_size(WG)
fn attention_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let flat = wid.x + wid.y * nwg.x;
    let b = flat / p.tiles;
    if b >= p.bh {
        return;
    }
    // Rows past tq still help load tiles (and meet every barrier).
    let row = (flat % p.tiles) * WG + lid.x;
    let live = row < p.tq;
    let r = min(row, p.tq - 1u);
    start_row(b, r);
    let kbase = b * p.tk;
    let bc = p.tile_keys;
    let vbase = bc * nd4();
    for (var t0 = 0u; t0 < p.tk; t0 += bc) {
        for (var e = lid.x; e < bc * nd4(); e += WG) {
            let j = t0 + e / nd4();
            kv_tile[e] = select(vec4<f32>(0.0), load_k(kbase + min(j, p.tk - 1u), e % nd4()), j < p.tk);
        }
        for (var e = lid.x; e < bc * ndv4(); e += WG) {
            let j = t0 + e / ndv4();
            kv_tile[vbase + e] = select(vec4<f32>(0.0), load_v(kbase + min(j, p.tk - 1u), e % ndv4()), j < p.tk);
        }
        workgroupBarrier();
        for (var c0 = 0u; c0 < bc; c0 += 4u) {
            let j0 = t0 + c0;
            let jv = vec4<u32>(j0, j0 + 1u, j0 + 2u, j0 + 3u);
            let valid = jv < vec4<u32>(p.tk);
            let j = min(jv, vec4<u32>(p.tk - 1u));
            let ko = c0 * nd4();
            var s = vec4<f32>(0.0);
            for (var i = 0u; i < nd4(); i++) {
                let qi = qs[i];
                s += vec4<f32>(dot(qi, kv_tile[ko + i]), dot(qi, kv_tile[ko + nd4() + i]),
                               dot(qi, kv_tile[ko + 2u * nd4() + i]), dot(qi, kv_tile[ko + 3u * nd4() + i]));
            }
            s += vec4<f32>(mask_at(b, r, j.x), mask_at(b, r, j.y),
                           mask_at(b, r, j.z), mask_at(b, r, j.w));
            let pr = online_update(s, valid);
            let vo = vbase + c0 * ndv4();
            for (var i = 0u; i < ndv4(); i++) {
                acc[i] += pr.x * kv_tile[vo + i] + pr.y * kv_tile[vo + ndv4() + i]
                        + pr.z * kv_tile[vo + 2u * ndv4() + i] + pr.w * kv_tile[vo + 3u * ndv4() + i];
            }
        }
        workgroupBarrier();
    }
    if live {
        finish_row(b, r);
    }
}
