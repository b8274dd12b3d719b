// Backward of fused scaled-dot-product attention (forward: attention.wgsl),
// FlashAttention-style: the probabilities are rebuilt from the saved row
// logsumexp, P_ij = exp(scale q_i.k_j + mask_ij - lse_i). With
// delta_i = dO_i . O_i:
//   dV_j = sum_i P_ij dO_i
//   dS_ij = P_ij (dO_i . v_j - delta_i)
//   dQ_i = scale sum_j dS_ij k_j,   dK_j = scale sum_i dS_ij q_i
// Fully masked rows have lse = +inf in the forward, so their P is 0 here.
//
// Head dims (up to 512) are uniforms on lavapipe: with constant bounds
// LLVM unrolls the vec4 loops completely and a cold lavapipe compile of
// three kernels took 20-35 s at d = 32..64 (1-2 s this way). GPUs get them
// as override constants D4C, DV4C instead. q, k, v, out and dout are read
// as vec4 views (ALIGNED: d % 4 == 0 and dv % 4 == 0, else a chunk is
// shifted out of two neighbouring vec4s).
//
// (an earlier version: three kernels, one invocation per output row, delta a kernel of its
//   own, rows read with scalar loads behind per-element bounds branches,
//   and attn_dkv recomputing every score (four products where the dense
//   backward needs two). lavapipe [32 slices, T = 30, d = 64]: forward
//   0.8-1.3 ms, forward + backward 14-22 ms.)
// lanes (this file; the lavapipe variant is subgroup, attention_backward_subgroup.wgsl):
//   two barrier-free kernels, all invocations of a workgroup in one
//   (batch, head) slice so the K/V (Q/dO) reads of the inner loops are
//   uniform across the workgroup:
//   `attn_bwd_q`   one invocation per query row: delta_i from O_i and dO_i,
//                  then per key P_ij, dS_ij and dQ_i; P and dS go to a
//                  [slices, tq, tk] vec2 matrix `pds`,
//   `attn_bwd_kv`  one invocation per key row: dV_j and dK_j from pds, Q
//                  and dO (two products, no score recomputed).
//   The forward never writes a Tq x Tk matrix; the backward trades one
//   (8 bytes per score) for half of its products. A launch covers the
//   slices s0 .. s0 + nb so that pds fits the storage binding limit.
//   lavapipe, same shape, with the subgroup kernels: forward + backward 4.5-7 ms
//   (3.5-4.5x the forward; five products against the forward's two).

//! include common/attention_backward_rows.wgsl

// Invocations (= rows) per workgroup.
override WG: u32 = 8u;

@compute @workgroup_size(WG)
fn attn_bwd_q(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = wid.x + wid.y * nwg.x;
    let sl = g / p.tiles;
    let i = (g % p.tiles) * WG + lid.x;
    if sl >= p.nb || i >= p.tq {
        return;
    }
    let s = p.s0 + sl;
    let row = s * p.tq + i;
    // reg_a = q_i, reg_b = dO_i, reg_c = dQ_i.
    let delta = start_query_row(row);
    let l = lse[row];
    let pbase = (sl * p.tq + i) * p.tk;
    for (var j = 0u; j < p.tk; j++) {
        let kr = s * p.tk + j;
        var sc = 0.0;
        for (var c = 0u; c < nd4(); c++) {
            sc += dot(reg_a[c], load_k(kr, c));
        }
        var dp = 0.0;
        for (var c = 0u; c < ndv4(); c++) {
            dp += dot(reg_b[c], load_v(kr, c));
        }
        let pij = exp(p.scale * sc + mask_at(s, i, j) - l);
        let ds = pij * (dp - delta);
        pds[pbase + j] = vec2<f32>(pij, ds);
        for (var c = 0u; c < nd4(); c++) {
            reg_c[c] += ds * load_k(kr, c);
        }
    }
    store_query_row(row);
}

@compute @workgroup_size(WG)
fn attn_bwd_kv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = wid.x + wid.y * nwg.x;
    let sl = g / p.tiles;
    let j = (g % p.tiles) * WG + lid.x;
    if sl >= p.nb || j >= p.tk {
        return;
    }
    let s = p.s0 + sl;
    // reg_a = dK_j, reg_b = dV_j.
    clear_key_row();
    for (var i = 0u; i < p.tq; i++) {
        let pd = pds_kv[(sl * p.tq + i) * p.tk + j];
        let row = s * p.tq + i;
        for (var c = 0u; c < ndv4(); c++) {
            reg_b[c] += pd.x * load_do_kv(row, c);
        }
        for (var c = 0u; c < nd4(); c++) {
            reg_a[c] += pd.y * load_q_kv(row, c);
        }
    }
    let kr = s * p.tk + j;
    store_key_row(kr);
}
