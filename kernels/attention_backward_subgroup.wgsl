// Backward of fused attention, sharing row loads across a subgroup. Same
// math, Params, bindings, pds matrix and conventions as
// attention_backward.wgsl (lanes); this is its lavapipe variant.
//
// subgroup (vs lanes): a workgroup is one subgroup of SG invocations (lavapipe: 8), as in
//   the forward's attention_subgroup.wgsl. In lanes all invocations read the
//   same K/V (Q/dO) row; here rows go in blocks of 2 SG: for each vec4
//   chunk, lane c loads chunk i of rows r0 + c and r0 + SG + c (one vec4
//   load each) and the others read them with subgroupShuffle (register
//   moves). Two rows per lane halve the per-lane scratch traffic of the
//   accumulator rows (llvmpipe keeps dynamically indexed private arrays
//   in per-lane scratch memory): at d = 512 the kernels ran 25-35% faster
//   than with one row per lane, the same at d = 64.
//   `attn_bwd_q_subgroup`  SG query rows (one per lane) against 2 SG keys
//                          at a time: scores and dO.v, then dQ += dS k
//                          from a second pass over the block's K.
//   `attn_bwd_kv_subgroup` SG key rows against 2 SG queries at a time:
//                          dV += P dO and dK += dS q; each lane reads its
//                          own column of pds.
//   Needs Features::SUBGROUP and a fixed subgroup size SG <= 16.
//   lavapipe [32 slices, T = 30]: these two kernels take 2.5-3x the
//   forward at d = 64, 128 and 512 (the lanes kernels take ~12x at d = 64: the shared
//   rows' loads and the accumulators' scratch traffic per row dominate).

//! include common/attention_backward_rows.wgsl

// The adapter's subgroup size = workgroup size.
override SG: u32 = 8u;

const MAX_SG: u32 = 16u;
// Rows per block: two per lane.
const MAX_BLOCK: u32 = 2u * MAX_SG;

// Per row of the current block: scores then P (x), dO.v then dS (y).
var<private> blk: array<vec2<f32>, MAX_BLOCK>;

@compute @workgroup_size(SG)
fn attn_bwd_q_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                       @builtin(local_invocation_id) lid: vec3<u32>,
                       @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = wid.x + wid.y * nwg.x;
    let sl = g / p.tiles;
    if sl >= p.nb {
        return;
    }
    let s = p.s0 + sl;
    let lane = lid.x;
    // Lanes past tq keep loading for the others; they write nothing.
    let i = (g % p.tiles) * SG + lane;
    let live = i < p.tq;
    let ir = min(i, p.tq - 1u);
    let row = s * p.tq + ir;
    // reg_a = q_i, reg_b = dO_i, reg_c = dQ_i.
    let delta = start_query_row(row);
    let l = lse[row];
    let pbase = (sl * p.tq + ir) * p.tk;
    for (var j0 = 0u; j0 < p.tk; j0 += 2u * SG) {
        // This lane's two keys of the block (clamped to valid rows).
        let mine0 = s * p.tk + min(j0 + lane, p.tk - 1u);
        let mine1 = s * p.tk + min(j0 + SG + lane, p.tk - 1u);
        for (var c = 0u; c < 2u * SG; c++) {
            blk[c] = vec2<f32>(0.0);
        }
        for (var e = 0u; e < nd4(); e++) {
            let k0 = load_k(mine0, e);
            let k1 = load_k(mine1, e);
            let qe = reg_a[e];
            for (var c = 0u; c < SG; c++) {
                blk[c].x += dot(qe, subgroupShuffle(k0, c));
                blk[SG + c].x += dot(qe, subgroupShuffle(k1, c));
            }
        }
        for (var e = 0u; e < ndv4(); e++) {
            let v0 = load_v(mine0, e);
            let v1 = load_v(mine1, e);
            let ge = reg_b[e];
            for (var c = 0u; c < SG; c++) {
                blk[c].y += dot(ge, subgroupShuffle(v0, c));
                blk[SG + c].y += dot(ge, subgroupShuffle(v1, c));
            }
        }
        for (var c = 0u; c < 2u * SG; c++) {
            blk[c].x *= p.scale;
        }
        if p.has_mask == 1u {
            let mrow = ((s / p.mask_div) * p.tq + ir) * p.tk;
            for (var c = 0u; c < 2u * SG; c++) {
                blk[c].x += mask[mrow + min(j0 + c, p.tk - 1u)];
            }
        }
        for (var c = 0u; c < 2u * SG; c++) {
            let pij = select(0.0, exp(blk[c].x - l), j0 + c < p.tk);
            blk[c] = vec2<f32>(pij, pij * (blk[c].y - delta));
        }
        // Constant bounds keep blk in registers (a dynamic index would put
        // it in per-lane scratch memory).
        if live {
            for (var c = 0u; c < 2u * SG; c++) {
                if j0 + c < p.tk {
                    pds[pbase + j0 + c] = blk[c];
                }
            }
        }
        for (var e = 0u; e < nd4(); e++) {
            let k0 = load_k(mine0, e);
            let k1 = load_k(mine1, e);
            var a = reg_c[e];
            for (var c = 0u; c < SG; c++) {
                a += blk[c].y * subgroupShuffle(k0, c) + blk[SG + c].y * subgroupShuffle(k1, c);
            }
            reg_c[e] = a;
        }
    }
    if live {
        store_query_row(row);
    }
}

@compute @workgroup_size(SG)
fn attn_bwd_kv_subgroup(@builtin(workgroup_id) wid: vec3<u32>,
                        @builtin(local_invocation_id) lid: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = wid.x + wid.y * nwg.x;
    let sl = g / p.tiles;
    if sl >= p.nb {
        return;
    }
    let s = p.s0 + sl;
    let lane = lid.x;
    let j = (g % p.tiles) * SG + lane;
    let jr = min(j, p.tk - 1u);
    // reg_a = dK_j, reg_b = dV_j.
    clear_key_row();
    for (var i0 = 0u; i0 < p.tq; i0 += 2u * SG) {
        // This lane's two query rows of the block, and its column of the
        // block's P and dS (zero past tq).
        let mine0 = s * p.tq + min(i0 + lane, p.tq - 1u);
        let mine1 = s * p.tq + min(i0 + SG + lane, p.tq - 1u);
        for (var c = 0u; c < 2u * SG; c++) {
            let i = i0 + c;
            let pd = pds_kv[(sl * p.tq + min(i, p.tq - 1u)) * p.tk + jr];
            blk[c] = select(vec2<f32>(0.0), pd, i < p.tq);
        }
        for (var e = 0u; e < ndv4(); e++) {
            let g0 = load_do_kv(mine0, e);
            let g1 = load_do_kv(mine1, e);
            var a = reg_b[e];
            for (var c = 0u; c < SG; c++) {
                a += blk[c].x * subgroupShuffle(g0, c) + blk[SG + c].x * subgroupShuffle(g1, c);
            }
            reg_b[e] = a;
        }
        for (var e = 0u; e < nd4(); e++) {
            let q0 = load_q_kv(mine0, e);
            let q1 = load_q_kv(mine1, e);
            var a = reg_a[e];
            for (var c = 0u; c < SG; c++) {
                a += blk[c].y * subgroupShuffle(q0, c) + blk[SG + c].y * subgroupShuffle(q1, c);
            }
            reg_a[e] = a;
        }
    }
    if j < p.tk {
        let kr = s * p.tk + j;
        store_key_row(kr);
    }
}
