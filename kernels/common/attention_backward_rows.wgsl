// Parameters, bindings and row access of the attention backward kernels
// (attention_backward, attention_backward_subgroup).

//! include common/attention_rows.wgsl

struct Params {
    // slices of this launch, and the first one
    nb: u32,
    s0: u32,
    // query and key rows per slice
    tq: u32, tk: u32,
    // workgroups per slice: ceil(rows / WG)
    tiles: u32,
    scale: f32,
    // whether a mask is bound, and how many consecutive slices share one
    // [tq, tk] mask matrix
    has_mask: u32, mask_div: u32,
    // head dims of q/k and of v/out (at most 4 * MAX_D4 = 512), then in vec4s
    d: u32, dv: u32, d4: u32, dv4: u32,
}

@group(0) @binding(0) var<uniform> p: Params;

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

// Starts query row `row`: reg_a = q_i, reg_b = dO_i, reg_c = dQ_i = 0;
// returns delta_i = dO_i . O_i.
fn start_query_row(row: u32) -> f32 {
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
    return delta;
}

// Writes dQ_i = scale reg_c.
fn store_query_row(row: u32) {
    for (var c = 0u; c < nd4(); c++) {
        store_dq(row * p.d + 4u * c, p.scale * reg_c[c], p.d - 4u * c);
    }
}

// Starts key row j: reg_a = dK_j = 0, reg_b = dV_j = 0.
fn clear_key_row() {
    for (var c = 0u; c < nd4(); c++) {
        reg_a[c] = vec4<f32>(0.0);
    }
    for (var c = 0u; c < ndv4(); c++) {
        reg_b[c] = vec4<f32>(0.0);
    }
}

// Writes dK_j = scale reg_a and dV_j = reg_b of key row kr.
fn store_key_row(kr: u32) {
    for (var c = 0u; c < nd4(); c++) {
        store_dk(kr * p.d + 4u * c, p.scale * reg_a[c], p.d - 4u * c);
    }
    for (var c = 0u; c < ndv4(); c++) {
        store_dv(kr * p.dv + 4u * c, reg_b[c], p.dv - 4u * c);
    }
}
