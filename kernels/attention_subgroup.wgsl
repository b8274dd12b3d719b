// Fused scaled-dot-product attention, forward, sharing K/V loads across a
// subgroup. Same math, Params, bindings and conventions as attention.wgsl
// (additive mask, lse output, fully -inf rows give out = 0, lse = +inf,
// head dims up to 512 as uniforms, vec4 views of q/k/v).
//
// subgroup `attention_subgroup` (vs lanes): a workgroup is one subgroup of SG invocations,
//   one query row each, and keys go in blocks of 2 SG. For every vec4
//   chunk of the head dim, lane c loads chunk i of keys j0 + c and
//   j0 + SG + c (one distinct load per lane each) and the others read them
//   with subgroupShuffle. In lanes every lane loads every K/V element itself,
//   and llvmpipe turns each of those loads into an 8-step per-lane loop,
//   so lanes is load-bound; here there is one load per element per subgroup
//   and the shuffles are register moves. Two keys per lane halve the reads
//   of qs and the read-modify-writes of acc per key (llvmpipe keeps these
//   dynamically indexed arrays in per-lane scratch memory): 15-25% faster
//   at d = 512, about the same at d = 64.
//   Needs Features::SUBGROUP and a fixed subgroup size SG (lavapipe: 8).

//! include common/attention_forward.wgsl

// The adapter's subgroup size = workgroup size = keys per block (<= 16).
override SG: u32 = 8u;

const MAX_SG: u32 = 16u;
const MAX_BLOCK: u32 = 2u * MAX_SG;

// Scores, then probabilities, of the current key block (2 SG keys; loops
// over it have constant bounds so that it stays in registers).
var<private> score: array<f32, MAX_BLOCK>;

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
    for (var i = 0u; i < nd4(); i++) {
        qs[i] = load_q(b * p.tq + r, i) * p.scale;
    }
    for (var i = 0u; i < ndv4(); i++) {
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
        for (var i = 0u; i < nd4(); i++) {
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
        for (var i = 0u; i < ndv4(); i++) {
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
        finish_row(b * p.tq + row, m, l);
    }
}
