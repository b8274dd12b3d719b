// Backward of softmax and log-softmax over the last axis (forward:
// softmax.wgsl), from the saved output y:
//   softmax:      dx = y * (dy - sum(dy * y))
//   log-softmax:  dx = dy - exp(y) * sum(dy)
//
// One invocation per row, two passes, no barriers.

struct Params {
    rows: u32,
    n: u32,
    log: u32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> y: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> dx: array<f32>;

@compute @workgroup_size(64)
fn softmax_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if row >= p.rows {
        return;
    }
    let base = row * p.n;
    var s = 0.0;
    for (var j = 0u; j < p.n; j++) {
        if p.log == 1u {
            s += dy[base + j];
        } else {
            s += dy[base + j] * y[base + j];
        }
    }
    for (var j = 0u; j < p.n; j++) {
        let i = base + j;
        if p.log == 1u {
            dx[i] = dy[i] - exp(y[i]) * s;
        } else {
            dx[i] = y[i] * (dy[i] - s);
        }
    }
}
