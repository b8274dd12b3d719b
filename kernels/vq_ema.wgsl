// EMA codebook of a vector quantiser (SPEC §4, the official QuantizeEMAReset):
// batch rows x [N, D] assigned to codes idx [N] (u32); per code k
//   count_b[k]    = #{r : idx[r] = k},  sum_b[k, :] = sum of those rows of x
//   code_sum'     = mu * code_sum   + (1 - mu) * sum_b
//   code_count'   = mu * code_count + (1 - mu) * count_b
//   codebook'[k]  = code_sum'[k] / code_count'[k]  if code_count'[k] >= threshold
//                 = x[bits(seed, offset + k) mod N] otherwise (dead code reset)
// with bits() the counter-based generator of gumbel.wgsl (same definition), so
// a reset is reproducible from (seed, offset). Dead codes keep their decayed
// sum and count. Indices >= K match no code and are ignored.
//
// v1, entry points:
// - ema_update / ema_update_vec4 (D % 4 == 0): one invocation per (code, 1 or
//   4 dims), codes outer, so consecutive lanes share a code and read the same
//   idx[r]. Each scans all N indices in row order and adds the rows that
//   picked its code: a gather in a fixed order instead of a scatter with
//   atomics, so the sums are deterministic. O(K N) index reads, O(N D) row
//   reads. Results go to fresh buffers (no invocation reads what another
//   writes).
// - init_codebook: codebook = code_sum = x[k mod N] (the first batch's rows),
//   plus, when N < K, Gaussian noise of std `noise_std` (Box-Muller from
//   counters offset + 2 (k D + j) and + 1) so repeated rows differ. The
//   launcher fills code_count with ones.

struct Params {
    n: u32,
    k: u32,
    d: u32,
    seed: u32,
    offset: u32,
    mu: f32,
    threshold: f32,
    noise_std: f32,
}

@group(0) @binding(0) var<uniform> p: Params;

// ema_update (scalar) and ema_update_vec4
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read> sum_in: array<f32>;
@group(0) @binding(3) var<storage, read> sum_in4: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> count_in: array<f32>;
@group(0) @binding(5) var<storage, read_write> sum_out: array<f32>;
@group(0) @binding(5) var<storage, read_write> sum_out4: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> count_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> codebook_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> codebook_out4: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> batch_count: array<u32>;

// init_codebook
@group(0) @binding(1) var<storage, read> init_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> init_codebook_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> init_sum_out: array<f32>;

const TWO_POW_M23: f32 = 1.1920928955078125e-7;
const PI: f32 = 3.14159265358979;

fn pcg(v: u32) -> u32 {
    let s = v * 747796405u + 2891336453u;
    let w = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    return (w >> 22u) ^ w;
}

fn random_bits(c: u32) -> u32 {
    return pcg(pcg(c + pcg(p.seed)) ^ p.seed);
}

fn uniform_of(bits: u32) -> f32 {
    return (f32(bits >> 9u) + 0.5) * TWO_POW_M23;
}

fn flat_id(wid: vec3<u32>, lid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * 64u + lid.x;
}

// Batch count of code k and whether k survives; writes count_out/batch_count
// from the invocation with lane == 0 of the code.
fn finish_count(k: u32, cnt: u32, lane: u32) -> f32 {
    let c_new = p.mu * count_in[k] + (1.0 - p.mu) * f32(cnt);
    if lane == 0u {
        count_out[k] = c_new;
        batch_count[k] = cnt;
    }
    return c_new;
}

@compute @workgroup_size(64)
fn ema_update(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(wid, lid, nwg);
    if i >= p.k * p.d {
        return;
    }
    let j = i % p.d;
    let k = i / p.d;
    var cnt = 0u;
    var s = 0.0;
    for (var r = 0u; r < p.n; r++) {
        if idx[r] == k {
            cnt += 1u;
            s += x[r * p.d + j];
        }
    }
    let c_new = finish_count(k, cnt, j);
    let s_new = p.mu * sum_in[i] + (1.0 - p.mu) * s;
    sum_out[i] = s_new;
    if c_new >= p.threshold {
        codebook_out[i] = s_new / c_new;
    } else {
        let row = random_bits(p.offset + k) % p.n;
        codebook_out[i] = x[row * p.d + j];
    }
}

@compute @workgroup_size(64)
fn ema_update_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let d4 = p.d / 4u;
    let i = flat_id(wid, lid, nwg);
    if i >= p.k * d4 {
        return;
    }
    let j = i % d4;
    let k = i / d4;
    var cnt = 0u;
    var s = vec4<f32>(0.0);
    for (var r = 0u; r < p.n; r++) {
        if idx[r] == k {
            cnt += 1u;
            s += x4[r * d4 + j];
        }
    }
    let c_new = finish_count(k, cnt, j);
    let s_new = p.mu * sum_in4[i] + (1.0 - p.mu) * s;
    sum_out4[i] = s_new;
    if c_new >= p.threshold {
        codebook_out4[i] = s_new / c_new;
    } else {
        let row = random_bits(p.offset + k) % p.n;
        codebook_out4[i] = x4[row * d4 + j];
    }
}

@compute @workgroup_size(64)
fn init_codebook(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_id(wid, lid, nwg);
    if i >= p.k * p.d {
        return;
    }
    let j = i % p.d;
    let k = i / p.d;
    var v = init_x[(k % p.n) * p.d + j];
    if p.n < p.k {
        let c = p.offset + 2u * i;
        let u1 = uniform_of(random_bits(c));
        let u2 = uniform_of(random_bits(c + 1u));
        // cos(2 pi u2) as -cos(2 pi (u2 - 1/2)): the argument stays in [-pi, pi],
        // where GPU cosines are accurate.
        v += p.noise_std * sqrt(-2.0 * log(u1)) * -cos(2.0 * PI * (u2 - 0.5));
    }
    init_codebook_out[i] = v;
    init_sum_out[i] = v;
}
