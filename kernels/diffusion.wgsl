// Diffusion (DDPM / DDIM) on the device: standard normal noise from the
// counter-based RNG, the forward process q(x_t | x0) with a timestep per row,
// and one fused reverse (sampler) step with classifier-free guidance.
// The reference (reference/src/diffusion.rs) implements the same definitions
// in f64.
//
// Noise: element i of a draw at (seed, offset) consumes the two counters
// offset + 2i and offset + 2i + 1 (common/rng.wgsl):
//   u1 = uniform(bits(seed, offset + 2i)), u2 = uniform(bits(seed, offset + 2i + 1))
//   z  = sqrt(2 e) * cos(2 pi (u2 - 1/2)),  e = -ln(u1)            (Box-Muller)
// e is evaluated as in gumbel.wgsl: for u1 > 1/2 from v = 1 - u1 (exact) as
// 2 atanh(v / (2 - v)) by its odd series, since Vulkan bounds log only
// absolutely near 1, where e is tiny. The angle is centred so that it lies in
// (-pi, pi), the range where Vulkan bounds cos's error (2^-11 absolutely;
// lavapipe is far better, see tests/diffusion_kernels.rs).
//
// No entry point has a backward, by design: diffusion trains the denoiser on
// its predicted x0, so gradients flow through the denoiser's output only.
// x_t is an input to the denoiser (a constant on the tape), and the sampler
// runs without gradients.
//
// Entry points (one invocation per element; no workgroup memory):
// - normal_fill: out[i] = z_i.
// - q_sample: out[r, j] = sqrt(ab[t_r]) x0[r, j] + sqrt(1 - ab[t_r]) eps[r, j]
//   over n elements in rows of d, t_rows[r] the row's timestep (clamped to
//   steps - 1) and table[2 t] = sqrt(ab_t), table[2 t + 1] = sqrt(1 - ab_t)
//   (the host computes them in f64). eps is z_i (noise = 0) or noise_in[i]
//   (noise = 1).
// - sampler_step: out[i] = c_x0 * x0 + c_xt * x_t[i] + sigma * eps_i, with
//   x0 = x0_uncond[i] + guidance * (x0_cond[i] - x0_uncond[i]) when guided = 1,
//   else x0_cond[i]. Both the DDPM posterior step and the DDIM step take
//   this form (the host derives c_x0, c_xt, sigma in f64); with sigma = 0 no
//   noise is read or drawn. eps_i as in q_sample.

//! include common/index.wgsl
//! include common/rng.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

struct Params {
    // Elements.
    n: u32,
    // q_sample: row length (elements per timestep).
    d: u32,
    seed: u32,
    offset: u32,
    // 0: noise from the generator, 1: from noise_in.
    noise: u32,
    // sampler_step: 1 to combine x0_cond and x0_uncond.
    guided: u32,
    // q_sample: rows of the coefficient table.
    steps: u32,
    _pad0: u32,
    c_x0: f32,
    c_xt: f32,
    sigma: f32,
    guidance: f32,
}

@group(0) @binding(0) var<uniform> p: Params;

// normal_fill
@group(0) @binding(1) var<storage, read_write> fill_out: array<f32>;
// q_sample
@group(0) @binding(1) var<storage, read> x0: array<f32>;
@group(0) @binding(2) var<storage, read> t_rows: array<u32>;
@group(0) @binding(3) var<storage, read> table: array<f32>;
// sampler_step
@group(0) @binding(1) var<storage, read> x_t: array<f32>;
@group(0) @binding(2) var<storage, read> x0_cond: array<f32>;
@group(0) @binding(3) var<storage, read> x0_uncond: array<f32>;
// q_sample and sampler_step
@group(0) @binding(4) var<storage, read> noise_in: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

const TWO_PI: f32 = 6.2831853071795865;

// -ln(u) for u = (m + 1/2) 2^-23, v = 1 - u.
fn neg_log(u: f32, v: f32) -> f32 {
    let t = v / (2.0 - v);
    let t2 = t * t;
    let odd = 1.0 + t2 * (1.0 / 3.0 + t2 * (0.2 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0 + t2 * (1.0 / 11.0
        + t2 * (1.0 / 13.0 + t2 * (1.0 / 15.0 + t2 / 17.0)))))));
    return select(-log(u), 2.0 * t * odd, v < 0.5);
}

// Standard normal i of the draw at (p.seed, p.offset).
fn normal_at(i: u32) -> f32 {
    let c = p.offset + 2u * i;
    let m = random_bits(p.seed, c) >> 9u;
    let u1 = (f32(m) + 0.5) * TWO_POW_M23;
    let v1 = (f32(8388607u - m) + 0.5) * TWO_POW_M23;
    let u2 = uniform_of(random_bits(p.seed, c + 1u));
    return sqrt(2.0 * neg_log(u1, v1)) * cos(TWO_PI * (u2 - 0.5));
}

fn eps_at(i: u32) -> f32 {
    if p.noise == 1u {
        return noise_in[i];
    }
    return normal_at(i);
}

@compute @workgroup_size(WG)
fn normal_fill(ids: FlatIds) {
    let i = flat_id(ids);
    if i < p.n {
        fill_out[i] = normal_at(i);
    }
}

@compute @workgroup_size(WG)
fn q_sample(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    let t = min(t_rows[i / p.d], p.steps - 1u);
    out[i] = table[2u * t] * x0[i] + table[2u * t + 1u] * eps_at(i);
}

@compute @workgroup_size(WG)
fn sampler_step(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.n {
        return;
    }
    var pred = x0_cond[i];
    if p.guided == 1u {
        let u = x0_uncond[i];
        pred = u + p.guidance * (pred - u);
    }
    var x = p.c_x0 * pred + p.c_xt * x_t[i];
    if p.sigma != 0.0 {
        x += p.sigma * eps_at(i);
    }
    out[i] = x;
}
