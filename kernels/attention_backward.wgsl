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
// v1: three kernels, one invocation per output row, delta a kernel of its
//   own, rows read with scalar loads behind per-element bounds branches,
//   and attn_dkv recomputing every score (four products where the dense
//   backward needs two). lavapipe [32 slices, T = 30, d = 64]: forward
//   0.8-1.3 ms, forward + backward 14-22 ms.
// v2 (this file; the lavapipe variant is attention_backward_v3_subgroup.wgsl):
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
//   lavapipe, same shape, with the v3 kernels: forward + backward 4.5-7 ms
//   (3.5-4.5x the forward; five products against the forward's two).

struct Params {
    // slices of this launch, and the first one
    nb: u32,
    s0: u32,
    tq: u32,
    tk: u32,
    // workgroups per slice: ceil(rows / WG)
    tiles: u32,
    scale: f32,
    has_mask: u32,
    // consecutive slices that share one [tq, tk] mask matrix
    mask_div: u32,
    d: u32,
    dv: u32,
    d4: u32,
    dv4: u32,
}

override ALIGNED: bool = true;
override WG: u32 = 8u;

const MAX_D4: u32 = 128u;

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


// attn_bwd_q
@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> o: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> dout: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> lse: array<f32>;
// A one-element dummy when has_mask = 0.
@group(0) @binding(7) var<storage, read> mask: array<f32>;
@group(0) @binding(8) var<storage, read_write> dq: array<f32>;
@group(0) @binding(9) var<storage, read_write> pds: array<vec2<f32>>;

// attn_bwd_kv
@group(0) @binding(1) var<storage, read> q_kv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dout_kv: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> pds_kv: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read_write> dk: array<f32>;
@group(0) @binding(5) var<storage, read_write> dv: array<f32>;

// Two rows of accumulators and one of inputs per invocation.
var<private> reg_a: array<vec4<f32>, MAX_D4>;
var<private> reg_b: array<vec4<f32>, MAX_D4>;
var<private> reg_c: array<vec4<f32>, MAX_D4>;

// Elements 0..3 of the 8 in a, b starting at sh, zero from `left` on.
fn funnel(a: vec4<f32>, b: vec4<f32>, sh: u32, left: u32) -> vec4<f32> {
    var r = select(a, vec4<f32>(a.yzw, b.x), sh == 1u);
    r = select(r, vec4<f32>(a.zw, b.xy), sh == 2u);
    r = select(r, vec4<f32>(a.w, b.xyz), sh == 3u);
    return select(vec4<f32>(0.0), r, vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(left));
}

// vec4 `i` of row `r` of a [rows, d] (q, k) or [rows, dv] (v, o, dout)
// matrix, zero past the row end.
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

fn load_o(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return o[r * ndv4() + i];
    }
    let e = r * p.dv + 4u * i;
    return funnel(o[e / 4u], o[min(e / 4u + 1u, arrayLength(&o) - 1u)], e % 4u, p.dv - 4u * i);
}

fn load_do(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return dout[r * ndv4() + i];
    }
    let e = r * p.dv + 4u * i;
    return funnel(dout[e / 4u], dout[min(e / 4u + 1u, arrayLength(&dout) - 1u)], e % 4u, p.dv - 4u * i);
}

fn load_q_kv(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return q_kv[r * nd4() + i];
    }
    let e = r * p.d + 4u * i;
    return funnel(q_kv[e / 4u], q_kv[min(e / 4u + 1u, arrayLength(&q_kv) - 1u)], e % 4u, p.d - 4u * i);
}

fn load_do_kv(r: u32, i: u32) -> vec4<f32> {
    if ALIGNED {
        return dout_kv[r * ndv4() + i];
    }
    let e = r * p.dv + 4u * i;
    return funnel(dout_kv[e / 4u], dout_kv[min(e / 4u + 1u, arrayLength(&dout_kv) - 1u)], e % 4u,
                  p.dv - 4u * i);
}

// Elements e..e+3 of a gradient, those of the row's `left` remaining ones.
fn store_dq(e: u32, a: vec4<f32>, left: u32) {
    if ALIGNED {
        dq[e] = a.x;
        dq[e + 1u] = a.y;
        dq[e + 2u] = a.z;
        dq[e + 3u] = a.w;
        return;
    }
    for (var c = 0u; c < min(left, 4u); c++) {
        dq[e + c] = a[c];
    }
}

fn store_dk(e: u32, a: vec4<f32>, left: u32) {
    if ALIGNED {
        dk[e] = a.x;
        dk[e + 1u] = a.y;
        dk[e + 2u] = a.z;
        dk[e + 3u] = a.w;
        return;
    }
    for (var c = 0u; c < min(left, 4u); c++) {
        dk[e + c] = a[c];
    }
}

fn store_dv(e: u32, a: vec4<f32>, left: u32) {
    if ALIGNED {
        dv[e] = a.x;
        dv[e + 1u] = a.y;
        dv[e + 2u] = a.z;
        dv[e + 3u] = a.w;
        return;
    }
    for (var c = 0u; c < min(left, 4u); c++) {
        dv[e + c] = a[c];
    }
}

fn mask_at(s: u32, i: u32, j: u32) -> f32 {
    if p.has_mask == 0u {
        return 0.0;
    }
    return mask[((s / p.mask_div) * p.tq + i) * p.tk + j];
}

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
    for (var c = 0u; c < nd4(); c++) {
        reg_a[c] = load_q(row, c);
        reg_c[c] = vec4<f32>(0.0);
    }
    var delta = 0.0;
    for (var c = 0u; c < ndv4(); c++) {
        let g4 = load_do(row, c);
        reg_b[c] = g4;
        delta += dot(g4, load_o(row, c));
    }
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
    for (var c = 0u; c < nd4(); c++) {
        store_dq(row * p.d + 4u * c, p.scale * reg_c[c], p.d - 4u * c);
    }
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
    for (var c = 0u; c < nd4(); c++) {
        reg_a[c] = vec4<f32>(0.0);
    }
    for (var c = 0u; c < ndv4(); c++) {
        reg_b[c] = vec4<f32>(0.0);
    }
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
    for (var c = 0u; c < nd4(); c++) {
        store_dk(kr * p.d + 4u * c, p.scale * reg_a[c], p.d - 4u * c);
    }
    for (var c = 0u; c < ndv4(); c++) {
        store_dv(kr * p.dv + 4u * c, reg_b[c], p.dv - 4u * c);
    }
}
