// Backward of layer norm over the last axis (forward: layernorm.wgsl).
//
// With xhat = (x - mean) * rstd and g = dy * weight:
//   dx = rstd * (g - mean(g) - xhat * mean(g * xhat))        per row
//   dweight = sum over rows of dy * xhat,  dbias = sum over rows of dy
//
// `layernorm_dx`: one invocation per row, two passes over the row, no
// barriers (the lavapipe-friendly shape: many rows of a few hundred).
// `layernorm_dparams`: one invocation per column summing over all rows;
// rows are read with a stride of n, which a GPU coalesces across the
// invocations of a workgroup.

struct Params {
    rows: u32,
    n: u32,
    has_weight: u32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read> mean: array<f32>;
@group(0) @binding(4) var<storage, read> rstd: array<f32>;
@group(0) @binding(5) var<storage, read> weight: array<f32>;
@group(0) @binding(6) var<storage, read_write> dx: array<f32>;

fn w(j: u32) -> f32 {
    if p.has_weight == 1u {
        return weight[j];
    }
    return 1.0;
}

@compute @workgroup_size(64)
fn layernorm_dx(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    let m = mean[row];
    let r = rstd[row];
    var sum_g = 0.0;
    var sum_gx = 0.0;
    for (var j = 0u; j < p.n; j++) {
        let xhat = (x[base + j] - m) * r;
        let g = dy[base + j] * w(j);
        sum_g += g;
        sum_gx += g * xhat;
    }
    let inv_n = 1.0 / f32(p.n);
    let mean_g = sum_g * inv_n;
    let mean_gx = sum_gx * inv_n;
    for (var j = 0u; j < p.n; j++) {
        let xhat = (x[base + j] - m) * r;
        let g = dy[base + j] * w(j);
        dx[base + j] = r * (g - mean_g - xhat * mean_gx);
    }
}

// dweight in [0, n), dbias in [n, 2n) of one output buffer.
@group(0) @binding(5) var<storage, read_write> dparams: array<f32>;

@compute @workgroup_size(64)
fn layernorm_dparams(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                     @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if j >= p.n {
        return;
    }
    var dw = 0.0;
    var db = 0.0;
    for (var row = 0u; row < p.rows; row++) {
        let i = row * p.n + j;
        let g = dy[i];
        dw += g * (x[i] - mean[row]) * rstd[row];
        db += g;
    }
    dparams[j] = dw;
    dparams[p.n + j] = db;
}
