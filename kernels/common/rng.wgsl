// Counter-based RNG shared by the sampling kernels (gumbel, vq_ema's dead-code
// reset): the bits of draw `c` depend only on (seed, c), so a run is
// reproducible whatever the dispatch shape.

const TWO_POW_M23: f32 = 1.1920928955078125e-7;

// PCG-style integer hash (one round of the RXS-M-XS output permutation).
fn pcg(v: u32) -> u32 {
    let s = v * 747796405u + 2891336453u;
    let w = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    return (w >> 22u) ^ w;
}

// 32 random bits for counter c under `seed`.
fn random_bits(seed: u32, c: u32) -> u32 {
    return pcg(pcg(c + pcg(seed)) ^ seed);
}

// The top 23 bits as a uniform in (0, 1), never exactly 0 or 1.
fn uniform_of(bits: u32) -> f32 {
    return (f32(bits >> 9u) + 0.5) * TWO_POW_M23;
}
