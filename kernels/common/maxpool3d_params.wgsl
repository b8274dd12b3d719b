// Parameters of the max-pool kernels, forward (maxpool3d) and backward
// (maxpool3d_backward): one layout, kernel 2, stride 2, floor.

struct Params {
    // Invocations: outputs / input elements (k2) or output pairs along x (x4).
    // Then the input and output spatial sizes.
    count: u32,
    d: u32,
    h: u32,
    w: u32,
    od: u32,
    oh: u32,
    ow: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;

// Where output pair i (x fastest) sits: pair along x, output y and z, and
// its (n, c) plane.
struct Pair {
    xp: u32,
    oy: u32,
    oz: u32,
    plane: u32,
}

fn pair_at(i: u32) -> Pair {
    let pairs = p.ow / 2u;
    let xp = i % pairs;
    var r = i / pairs;
    let oy = r % p.oh;
    r = r / p.oh;
    let oz = r % p.od;
    return Pair(xp, oy, oz, r / p.od);
}
