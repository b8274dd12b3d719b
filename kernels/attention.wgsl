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
// lanes `attention_lanes`: one invocation per query row, K and V read straight
//   from storage. All invocations of a workgroup share one (batch, head), so
//   their K/V addresses are uniform: llvmpipe loads each K/V element once per
//   8-lane vector and needs no barrier. The fallback of CPU adapters without
//   a fixed subgroup size.
// tiled `attention_tiled` (vs lanes): one invocation per query row, but the
//   workgroup first stages tile_keys keys and values in workgroup memory,
//   read by all rows of the workgroup (WG rows share every K/V load). The
//   tile is one array of TILE_VEC4 vec4s laid out per shape (tile_keys =
//   16 at d = dv <= 128, 4 at d = dv = 512). The GPU variant.

//! include common/attention_forward.wgsl

// Invocations (= query rows) per workgroup.
override WG: u32 = 8u;
// vec4s of the tiled variant's workgroup tile (K and V rows of tile_keys keys).
override TILE_VEC4: u32 = 1024u;

// Running max and sum of exp(score - m) of the online softmax.
var<private> m: f32;
var<private> l: f32;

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
    finish_row(b * p.tq + row, m, l);
}

// tiled variant's tile: the K rows of tile_keys keys (d4 vec4s each), then their V rows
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
        finish_row(b * p.tq + r, m, l);
    }
}
