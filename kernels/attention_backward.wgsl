// Backward of fused scaled-dot-product attention (forward: attention.wgsl),
// FlashAttention-style: the probabilities are rebuilt from the saved row
// logsumexp, P_ij = exp(scale q_i.k_j + mask_ij - lse_i), so no Tq x Tk
// matrix is stored. With delta_i = dO_i . O_i:
//   dV_j = sum_i P_ij dO_i
//   dS_ij = P_ij (dO_i . v_j - delta_i)
//   dQ_i = scale sum_j dS_ij k_j,   dK_j = scale sum_i dS_ij q_i
//
// v1: three barrier-free kernels, each invocation owning one output row and
// keeping its accumulators in vec4 registers (the lavapipe-friendly shape;
// all invocations of a workgroup share one (batch, head), so K/V/Q reads of
// the inner loop are uniform across the workgroup):
//   `attn_delta`  one invocation per query row: delta_i
//   `attn_dq`     one invocation per query row: loop over keys
//   `attn_dkv`    one invocation per key row: loop over queries
// Fully masked rows have lse = +inf in the forward, so their P is 0 here.

struct Params {
    bh: u32,
    tq: u32,
    tk: u32,
    // workgroups per (batch, head) slice: ceil(rows / WG)
    tiles: u32,
    scale: f32,
    has_mask: u32,
    // consecutive slices that share one [tq, tk] mask matrix
    mask_div: u32,
    // head dims of q/k and of v/out (at most 4 * MAX_D4)
    d: u32,
    dv: u32,
    _pad0: u32,
    _pad1: u32,
}

// Head dims are uniforms, not override constants: with constant bounds
// LLVM unrolls the vec4 loops completely and a cold lavapipe compile of
// these three kernels took 20-35 s at d = 32..64 (1-2 s this way).
override WG: u32 = 8u;

const MAX_D4: u32 = 32u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read> dout: array<f32>;
@group(0) @binding(5) var<storage, read> lse: array<f32>;
@group(0) @binding(6) var<storage, read> delta: array<f32>;
@group(0) @binding(7) var<storage, read> mask: array<f32>;
@group(0) @binding(8) var<storage, read_write> grad0: array<f32>;
@group(0) @binding(9) var<storage, read_write> grad1: array<f32>;

// Elements c..c+3 (c a multiple of 4) of a row of width w, zero past w.
fn q4(base: u32, c: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    for (var t = 0u; t < 4u; t++) {
        if c + t < p.d {
            r[t] = q[base + c + t];
        }
    }
    return r;
}

fn k4(base: u32, c: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    for (var t = 0u; t < 4u; t++) {
        if c + t < p.d {
            r[t] = k[base + c + t];
        }
    }
    return r;
}

fn v4(base: u32, c: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    for (var t = 0u; t < 4u; t++) {
        if c + t < p.dv {
            r[t] = v[base + c + t];
        }
    }
    return r;
}

fn do4(base: u32, c: u32) -> vec4<f32> {
    var r = vec4<f32>(0.0);
    for (var t = 0u; t < 4u; t++) {
        if c + t < p.dv {
            r[t] = dout[base + c + t];
        }
    }
    return r;
}

fn score(s: u32, i: u32, j: u32, qi: ptr<function, array<vec4<f32>, MAX_D4>>) -> f32 {
    let kb = (s * p.tk + j) * p.d;
    var acc = 0.0;
    for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
        acc += dot((*qi)[c], k4(kb, 4u * c));
    }
    var sc = p.scale * acc;
    if p.has_mask == 1u {
        sc += mask[((s / p.mask_div) * p.tq + i) * p.tk + j];
    }
    return sc;
}

fn row_of(wid: vec3<u32>, lid: vec3<u32>, nwg: vec3<u32>) -> vec2<u32> {
    let g = wid.x + wid.y * nwg.x;
    let s = g / p.tiles;
    let r = (g % p.tiles) * WG + lid.x;
    return vec2<u32>(s, r);
}

// delta_i = dO_i . O_i, with O in grad0's binding read as `o_saved`.
@group(0) @binding(1) var<storage, read> o_saved: array<f32>;
@group(0) @binding(2) var<storage, read> do_rows: array<f32>;
@group(0) @binding(3) var<storage, read_write> delta_out: array<f32>;

@compute @workgroup_size(WG)
fn attn_delta(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let sr = row_of(wid, lid, nwg);
    if sr.x >= p.bh || sr.y >= p.tq {
        return;
    }
    let row = sr.x * p.tq + sr.y;
    var acc = 0.0;
    for (var c = 0u; c < p.dv; c++) {
        acc += o_saved[row * p.dv + c] * do_rows[row * p.dv + c];
    }
    delta_out[row] = acc;
}

@compute @workgroup_size(WG)
fn attn_dq(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let sr = row_of(wid, lid, nwg);
    if sr.x >= p.bh || sr.y >= p.tq {
        return;
    }
    let s = sr.x;
    let i = sr.y;
    let row = s * p.tq + i;
    var qi: array<vec4<f32>, MAX_D4>;
    var doi: array<vec4<f32>, MAX_D4>;
    var dq: array<vec4<f32>, MAX_D4>;
    for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
        qi[c] = q4(row * p.d, 4u * c);
        dq[c] = vec4<f32>(0.0);
    }
    for (var c = 0u; c < (p.dv + 3u) / 4u; c++) {
        doi[c] = do4(row * p.dv, 4u * c);
    }
    let l = lse[row];
    let di = delta[row];
    for (var j = 0u; j < p.tk; j++) {
        let pij = exp(score(s, i, j, &qi) - l);
        let vb = (s * p.tk + j) * p.dv;
        var dp = 0.0;
        for (var c = 0u; c < (p.dv + 3u) / 4u; c++) {
            dp += dot(doi[c], v4(vb, 4u * c));
        }
        let ds = pij * (dp - di);
        let kb = (s * p.tk + j) * p.d;
        for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
            dq[c] += ds * k4(kb, 4u * c);
        }
    }
    for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
        for (var t = 0u; t < 4u; t++) {
            if 4u * c + t < p.d {
                grad0[row * p.d + 4u * c + t] = p.scale * dq[c][t];
            }
        }
    }
}

@compute @workgroup_size(WG)
fn attn_dkv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let sr = row_of(wid, lid, nwg);
    if sr.x >= p.bh || sr.y >= p.tk {
        return;
    }
    let s = sr.x;
    let j = sr.y;
    let krow = s * p.tk + j;
    var vj: array<vec4<f32>, MAX_D4>;
    var dk: array<vec4<f32>, MAX_D4>;
    var dv: array<vec4<f32>, MAX_D4>;
    for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
        dk[c] = vec4<f32>(0.0);
    }
    for (var c = 0u; c < (p.dv + 3u) / 4u; c++) {
        vj[c] = v4(krow * p.dv, 4u * c);
        dv[c] = vec4<f32>(0.0);
    }
    var qi: array<vec4<f32>, MAX_D4>;
    for (var i = 0u; i < p.tq; i++) {
        let row = s * p.tq + i;
        for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
            qi[c] = q4(row * p.d, 4u * c);
        }
        let pij = exp(score(s, i, j, &qi) - lse[row]);
        var dp = 0.0;
        for (var c = 0u; c < (p.dv + 3u) / 4u; c++) {
            let doi = do4(row * p.dv, 4u * c);
            dp += dot(doi, vj[c]);
            dv[c] += pij * doi;
        }
        let ds = pij * (dp - delta[row]);
        for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
            dk[c] += ds * qi[c];
        }
    }
    for (var c = 0u; c < (p.d + 3u) / 4u; c++) {
        for (var t = 0u; t < 4u; t++) {
            if 4u * c + t < p.d {
                grad0[krow * p.d + 4u * c + t] = p.scale * dk[c][t];
            }
        }
    }
    for (var c = 0u; c < (p.dv + 3u) / 4u; c++) {
        for (var t = 0u; t < 4u; t++) {
            if 4u * c + t < p.dv {
                grad1[krow * p.dv + 4u * c + t] = dv[c][t];
            }
        }
    }
}
