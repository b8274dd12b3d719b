// Row access shared by the attention kernels, forward (attention,
// attention_subgroup) and backward (attention_backward,
// attention_backward_subgroup). The including kernel binds q, k and v as
// vec4 views and the additive `mask`, and its Params has d, dv (head dims),
// d4, dv4 (the same in vec4s), tq, tk, has_mask and mask_div.

// d % 4 == 0 and dv % 4 == 0: rows start on a vec4, loads are plain vec4s.
override ALIGNED: bool = true;

const MAX_D4: u32 = 128u;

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

// The additive mask of query row `row`, key j in slice s (0 without a mask).
fn mask_at(s: u32, row: u32, j: u32) -> f32 {
    if p.has_mask == 0u {
        return 0.0;
    }
    return mask[((s / p.mask_div) * p.tq + row) * p.tk + j];
}
