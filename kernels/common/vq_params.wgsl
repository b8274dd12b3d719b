// Parameters of the VQ nearest-neighbour kernels (vq, vq_r12c8).

struct Params {
    n: u32,
    k: u32,
    d: u32,
    // Rows of the matrix sq_norms reads.
    rows: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
