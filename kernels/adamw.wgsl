// AdamW update and global gradient-norm clipping.
//
// v1: one invocation per parameter element, fused: the gradient is scaled by
// the clipping factor (read from a device buffer so the step needs no host
// round trip), weight decay is decoupled (PyTorch AdamW: p -= lr*wd*p first),
// and the moments are updated in place.
//
// v2 `adamw_step4` (vs v1 `adamw_step`): the same update, 4 elements per
// invocation as vec4 accesses, for tensors whose length is a multiple of 4
// (p.n then counts vec4s). On llvmpipe each storage access with a per-lane
// address is a loop over the lanes, so a vec4 access costs about what a
// scalar one does (docs/performance.md, change 7).
//
// Clipping is two small kernels: `sumsq_partial` writes one partial sum of
// squares per workgroup into slots [slot0, slot0 + groups) of a shared buffer
// (each gradient tensor gets its own slot range), then `clip_scale` (one
// workgroup) adds all slots and writes min(1, max_norm / (norm + 1e-6)).

struct AdamParams {
    n: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    // 1 - beta^t, computed on the host in f64.
    bias_c1: f32,
    bias_c2: f32,
}

@group(0) @binding(0) var<uniform> p: AdamParams;
@group(0) @binding(1) var<storage, read_write> param: array<f32>;
@group(0) @binding(2) var<storage, read> grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;
@group(0) @binding(5) var<storage, read> scale: array<f32>;

@group(0) @binding(1) var<storage, read_write> param4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> grad4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> m4: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> v4: array<vec4<f32>>;

// One AdamW update of 4 elements (the scalar kernel uses lane x): decoupled
// weight decay, then the moments, then the bias-corrected step.
struct Update {
    w: vec4<f32>,
    m: vec4<f32>,
    v: vec4<f32>,
}

fn adamw_update(w0: vec4<f32>, g: vec4<f32>, m0: vec4<f32>, v0: vec4<f32>) -> Update {
    let w = w0 - p.lr * p.weight_decay * w0;
    let mi = p.beta1 * m0 + (1.0 - p.beta1) * g;
    let vi = p.beta2 * v0 + (1.0 - p.beta2) * g * g;
    let m_hat = mi / p.bias_c1;
    let v_hat = vi / p.bias_c2;
    return Update(w - p.lr * m_hat / (sqrt(v_hat) + p.eps), mi, vi);
}

@compute @workgroup_size(256)
fn adamw_step4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if i >= p.n {
        return;
    }
    let u = adamw_update(param4[i], grad4[i] * scale[0], m4[i], v4[i]);
    m4[i] = u.m;
    v4[i] = u.v;
    param4[i] = u.w;
}

@compute @workgroup_size(256)
fn adamw_step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if i >= p.n {
        return;
    }
    let u = adamw_update(vec4<f32>(param[i]), vec4<f32>(grad[i] * scale[0]), vec4<f32>(m[i]),
                         vec4<f32>(v[i]));
    m[i] = u.m.x;
    v[i] = u.v.x;
    param[i] = u.w.x;
}
