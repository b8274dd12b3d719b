// Backward of max over an axis (forward: reduce.wgsl, which returns the
// argmax). With x viewed as [outer, n, inner] and the gradient and argmax
// as [outer, inner]:
//   dx[o, a, i] = g[o, i] if argmax[o, i] == a, else 0
// (ties went to the lowest index in the forward, so one element per
// reduced row receives the gradient, as in PyTorch's max(dim)).
//
// One invocation per element of dx; no atomics, no scatter.

struct Params {
    outer: u32,
    n: u32,
    inner: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> g: array<f32>;
@group(0) @binding(2) var<storage, read> argmax: array<u32>;
@group(0) @binding(3) var<storage, read_write> dx: array<f32>;

@compute @workgroup_size(256)
fn max_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if e >= p.outer * p.n * p.inner {
        return;
    }
    let i = e % p.inner;
    let a = (e / p.inner) % p.n;
    let o = e / (p.inner * p.n);
    let r = o * p.inner + i;
    dx[e] = select(0.0, g[r], argmax[r] == a);
}
