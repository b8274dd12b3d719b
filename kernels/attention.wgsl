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
// v1 `attention_lanes`: one invocation per query row, K and V read straight
//   from storage. All invocations of a workgroup share one (batch, head), so
//   their K/V addresses are uniform: llvmpipe loads each K/V element once per
//   8-lane vector and needs no barrier. The lavapipe variant.
// v2 `attention_tiled`: one invocation per query row as v1, but the
//   workgroup first stages BC keys and values in workgroup memory, read by
//   all rows of the workgroup (BR = WG rows share every K/V load). The GPU
//   variant.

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
    _pad: u32,
}

// Head dim of q and k, and of v and out: at most 4 * MAX_D4 = 128.
override D: u32 = 64u;
override DV: u32 = 64u;
override D4: u32 = (D + 3u) / 4u;
override DV4: u32 = (DV + 3u) / 4u;
// Invocations (= query rows) per workgroup.
override WG: u32 = 8u;
// Keys per workgroup-memory tile of v2 (a multiple of 4).
override BC: u32 = 16u;

const MAX_D4: u32 = 32u;
const FLT_MAX: f32 = 3.4028235e38;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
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

// vec4 `i` of a row of D (q, k) or DV (v) floats starting at `off`; zero
// past the row end. D is a constant per pipeline: aligned rows take the
// plain loads, the others clamp and select without branches.
fn load_q(off: u32, i: u32) -> vec4<f32> {
    if D % 4u == 0u {
        let e = off + 4u * i;
        return vec4<f32>(q[e], q[e + 1u], q[e + 2u], q[e + 3u]);
    }
    let c = 4u * i + vec4<u32>(0u, 1u, 2u, 3u);
    let e = off + min(c, vec4<u32>(D - 1u));
    return select(vec4<f32>(0.0), vec4<f32>(q[e.x], q[e.y], q[e.z], q[e.w]), c < vec4<u32>(D));
}

fn load_k(off: u32, i: u32) -> vec4<f32> {
    if D % 4u == 0u {
        let e = off + 4u * i;
        return vec4<f32>(k[e], k[e + 1u], k[e + 2u], k[e + 3u]);
    }
    let c = 4u * i + vec4<u32>(0u, 1u, 2u, 3u);
    let e = off + min(c, vec4<u32>(D - 1u));
    return select(vec4<f32>(0.0), vec4<f32>(k[e.x], k[e.y], k[e.z], k[e.w]), c < vec4<u32>(D));
}

fn load_v(off: u32, i: u32) -> vec4<f32> {
    if DV % 4u == 0u {
        let e = off + 4u * i;
        return vec4<f32>(v[e], v[e + 1u], v[e + 2u], v[e + 3u]);
    }
    let c = 4u * i + vec4<u32>(0u, 1u, 2u, 3u);
    let e = off + min(c, vec4<u32>(DV - 1u));
    return select(vec4<f32>(0.0), vec4<f32>(v[e.x], v[e.y], v[e.z], v[e.w]), c < vec4<u32>(DV));
}

fn start_row(b: u32, row: u32) {
    let off = (b * p.tq + row) * D;
    for (var i = 0u; i < D4; i++) {
        qs[i] = load_q(off, i) * p.scale;
    }
    for (var i = 0u; i < DV4; i++) {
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
    for (var i = 0u; i < DV4; i++) {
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
    let off = r * DV;
    for (var i = 0u; i < DV4; i++) {
        let o = acc[i] * inv;
        for (var c = 0u; c < 4u && 4u * i + c < DV; c++) {
            out[off + 4u * i + c] = o[c];
        }
    }
}

fn dot_q(kv: vec4<f32>, i: u32) -> f32 {
    return dot(qs[i], kv);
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
        let last = p.tk - 1u;
        let j = min(vec4<u32>(j0, j0 + 1u, j0 + 2u, j0 + 3u), vec4<u32>(last));
        let valid = vec4<u32>(j0, j0 + 1u, j0 + 2u, j0 + 3u) < vec4<u32>(p.tk);
        let o0 = (kbase + j.x) * D;
        let o1 = (kbase + j.y) * D;
        let o2 = (kbase + j.z) * D;
        let o3 = (kbase + j.w) * D;
        var s = vec4<f32>(0.0);
        for (var i = 0u; i < D4; i++) {
            s += vec4<f32>(dot_q(load_k(o0, i), i), dot_q(load_k(o1, i), i),
                           dot_q(load_k(o2, i), i), dot_q(load_k(o3, i), i));
        }
        s += vec4<f32>(mask_at(b, row, j.x), mask_at(b, row, j.y),
                       mask_at(b, row, j.z), mask_at(b, row, j.w));
        let pr = online_update(s, valid);
        let w0 = (kbase + j.x) * DV;
        let w1 = (kbase + j.y) * DV;
        let w2 = (kbase + j.z) * DV;
        let w3 = (kbase + j.w) * DV;
        for (var i = 0u; i < DV4; i++) {
            acc[i] += pr.x * load_v(w0, i) + pr.y * load_v(w1, i)
                    + pr.z * load_v(w2, i) + pr.w * load_v(w3, i);
        }
    }
    finish_row(b, row);
}

// v2 tiles: BC keys (values) of D4 (DV4) vec4s each, zero past tk.
var<workgroup> k_tile: array<vec4<f32>, BC * D4>;
var<workgroup> v_tile: array<vec4<f32>, BC * DV4>;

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
    for (var t0 = 0u; t0 < p.tk; t0 += BC) {
        for (var e = lid.x; e < BC * D4; e += WG) {
            let j = t0 + e / D4;
            k_tile[e] = select(vec4<f32>(0.0), load_k((kbase + min(j, p.tk - 1u)) * D, e % D4), j < p.tk);
        }
        for (var e = lid.x; e < BC * DV4; e += WG) {
            let j = t0 + e / DV4;
            v_tile[e] = select(vec4<f32>(0.0), load_v((kbase + min(j, p.tk - 1u)) * DV, e % DV4), j < p.tk);
        }
        workgroupBarrier();
        for (var c0 = 0u; c0 < BC; c0 += 4u) {
            let j0 = t0 + c0;
            let jv = vec4<u32>(j0, j0 + 1u, j0 + 2u, j0 + 3u);
            let valid = jv < vec4<u32>(p.tk);
            let j = min(jv, vec4<u32>(p.tk - 1u));
            var s = vec4<f32>(0.0);
            for (var i = 0u; i < D4; i++) {
                s += vec4<f32>(dot_q(k_tile[c0 * D4 + i], i), dot_q(k_tile[(c0 + 1u) * D4 + i], i),
                               dot_q(k_tile[(c0 + 2u) * D4 + i], i), dot_q(k_tile[(c0 + 3u) * D4 + i], i));
            }
            s += vec4<f32>(mask_at(b, r, j.x), mask_at(b, r, j.y),
                           mask_at(b, r, j.z), mask_at(b, r, j.w));
            let pr = online_update(s, valid);
            for (var i = 0u; i < DV4; i++) {
                acc[i] += pr.x * v_tile[c0 * DV4 + i] + pr.y * v_tile[(c0 + 1u) * DV4 + i]
                        + pr.z * v_tile[(c0 + 2u) * DV4 + i] + pr.w * v_tile[(c0 + 3u) * DV4 + i];
            }
        }
        workgroupBarrier();
    }
    if live {
        finish_row(b, r);
    }
}
