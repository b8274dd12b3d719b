// Fused scaled-dot-product attention, forward, sharing K/V loads across a
// subgroup. Same math, Params, bindings and conventions as attention.wgsl
// (additive mask, lse output, fully -inf rows give out = 0, lse = +inf,
// head dims up to 512 as uniforms, vec4 views of q/k/v).
//
// v3 `attention_subgroup`: a workgroup is one subgroup of SG invocations,
//   one query row each, and keys go in blocks of 2 SG. For every vec4
//   chunk of the head dim, lane c loads chunk i of keys j0 + c and
//   j0 + SG + c (one distinct load per lane each) and the others read them
//   with subgroupShuffle. In v1 every lane loads every K/V element itself,
//   and llvmpipe turns each of those loads into an 8-step per-lane loop,
//   so v1 is load-bound; here there is one load per element per subgroup
//   and the shuffles are register moves. Two keys per lane halve the reads
//   of qs and the read-modify-writes of acc per key (llvmpipe keeps these
//   dynamically indexed arrays in per-lane scratch memory): 15-25% faster
//   at d = 512, about the same at d = 64.
//   Needs Features::SUBGROUP and a fixed subgroup size SG (lavapipe: 8).

struct Params {
    bh: u32,
    tq: u32,
    tk: u32,
    tiles: u32,
    scale: f32,
    has_mask: u32,
    mask_div: u32,
    d: u32,
    dv: u32,
    d4: u32,
    dv4: u32,
    tile_keys: u32,
}

// d % 4 == 0 and dv % 4 == 0: rows start on a vec4.
override ALIGNED: bool = true;
// The adapter's subgroup size = workgroup size = keys per block (<= 16).
override SG: u32 = 8u;

const MAX_D4: u32 = 128u;
const MAX_SG: u32 = 16u;
const MAX_BLOCK: u32 = 2u * MAX_SG;
const FLT_MAX: f32 = 3.4028235e38;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read_write> lse: array<f32>;
@group(0) @binding(6) var<storage, read> mask: array<f32>;

var<private> qs: array<vec4<f32>, MAX_D4>;
var<private> acc: array<vec4<f32>, MAX_D4>;
// Scores, then probabilities, of the current key block (2 SG keys; loops
// over it have constant bounds so that it stays in registers).
var<private> score: array<f32, MAX_BLOCK>;

// Elements 0..3 of the 8 in a, b starting at sh, zero from `left` on.
fn funnel(a: vec4<f32>, b: vec4<f32>, sh: u32, left: u32) -> vec4<f32> {
    var r = select(a, vec4<f32>(a.yzw, b.x), sh == 1u);
    r = select(r, vec4<f32>(a.zw, b.xy), sh == 2u);
    r = select(r, vec4<f32>(a.w, b.xyz), sh == 3u);
    return select(vec4<f32>(0.0), r, vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(left));
}

// vec4 `i` of row `r` of q or k (width d) or v (width dv).
fn load_q(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return q[r * p.d4 + i];
    }
    let e = r * p.d + 4u * i;
    return funnel(q[e / 4u], q[min(e / 4u + 1u, arrayLength(&q) - 1u)], e % 4u, p.d - 4u * i);
}

fn load_k(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return k[r * p.d4 + i];
    }
    let e = r * p.d + 4u * i;
    return funnel(k[e / 4u], k[min(e / 4u + 1u, arrayLength(&k) - 1u)], e % 4u, p.d - 4u * i);
}

fn load_v(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return v[r * p.dv4 + i];
    }
    let e = r * p.dv + 4u * i;
    return funnel(v[e / 4u], v[min(e / 4u + 1u, arrayLength(&v) - 1u)], e % 4u, p.dv - 4u * i);
}

// Elements e..e+3 of out, those of the row's `left` remaining ones.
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

fn mask_at(b: u32, row: u32, j: u32) -> f32 {
    if p.has_mask == 0u {
        return 0.0;
    }
    return mask[((b / p.mask_div) * p.tq + row) * p.tk + j];
}

@compute @workgroup_size(SG)
fn attention_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                      @builtin(local_invocation_id) lid: vec3<u32>,
                      @builtin(num_workgroups) nwg: vec3<u32>) {
    let flat = wid.x + wid.y * nwg.x;
    let b = flat / p.tiles;
    if b >= p.bh {
        return;
    }
    let lane = lid.x;
    // Lanes past tq keep loading for the others; they write nothing.
    let row = (flat % p.tiles) * SG + lane;
    let r = min(row, p.tq - 1u);
    for (var i = 0u; i < p.d4; i++) {
        qs[i] = load_q(b * p.tq + r, i) * p.scale;
    }
    for (var i = 0u; i < p.dv4; i++) {
        acc[i] = vec4<f32>(0.0);
    }
    var m = -FLT_MAX;
    var l = 0.0;
    let kbase = b * p.tk;
    for (var j0 = 0u; j0 < p.tk; j0 += 2u * SG) {
        // This lane's two keys of the block (clamped to valid rows).
        let mine = kbase + min(j0 + lane, p.tk - 1u);
        let mine2 = kbase + min(j0 + SG + lane, p.tk - 1u);
        for (var c = 0u; c < 2u * SG; c++) {
            score[c] = 0.0;
        }
        for (var i = 0u; i < p.d4; i++) {
            let kv = load_k(mine, i);
            let kv2 = load_k(mine2, i);
            let qi = qs[i];
            for (var c = 0u; c < SG; c++) {
                score[c] += dot(qi, subgroupShuffle(kv, c));
                score[SG + c] += dot(qi, subgroupShuffle(kv2, c));
            }
        }
        var m_new = m;
        for (var c = 0u; c < 2u * SG; c++) {
            let j = j0 + c;
            score[c] = select(-FLT_MAX, score[c] + mask_at(b, r, min(j, p.tk - 1u)), j < p.tk);
            m_new = max(m_new, score[c]);
        }
        let corr = exp(m - m_new);
        l *= corr;
        for (var c = 0u; c < 2u * SG; c++) {
            let pr = select(0.0, exp(score[c] - m_new), j0 + c < p.tk);
            score[c] = pr;
            l += pr;
        }
        m = m_new;
        for (var i = 0u; i < p.dv4; i++) {
            let vv = load_v(mine, i);
            let vv2 = load_v(mine2, i);
            var a = acc[i] * corr;
            for (var c = 0u; c < SG; c++) {
                a += score[c] * subgroupShuffle(vv, c) + score[SG + c] * subgroupShuffle(vv2, c);
            }
            acc[i] = a;
        }
    }
    if row < p.tq {
        let o = b * p.tq + row;
        // l == 0: every score was -inf.
        let dead = l == 0.0;
        let inv = select(1.0 / l, 0.0, dead);
        lse[o] = select(m + log(l), bitcast<f32>(0x7f800000u), dead);
        for (var i = 0u; i < p.dv4; i++) {
            store_out(o * p.dv + 4u * i, acc[i] * inv, p.dv - 4u * i);
        }
    }
}
