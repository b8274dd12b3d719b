// EMA codebook of a vector quantiser (SPEC §4, the official QuantizeEMAReset):
// batch rows x [N, D] assigned to codes idx [N] (u32); per code k
//   count_b[k]    = #{r : idx[r] = k},  sum_b[k, :] = sum of those rows of x
//   code_sum'     = mu * code_sum   + (1 - mu) * sum_b
//   code_count'   = mu * code_count + (1 - mu) * count_b
//   codebook'[k]  = code_sum'[k] / code_count'[k]  if code_count'[k] >= threshold
//                 = x[r_k] otherwise (dead code reset), with
//   r_k = bits(seed, offset + k) mod N   (first_rows 0: ours, resets spread
//                                         over the batch)
//   r_k = k mod N                        (first_rows 1: the official
//                                         _tile(x)[:K], the first K rows)
// with bits() the counter-based generator of gumbel.wgsl (same definition), so
// a reset is reproducible from (seed, offset). With first_rows and N < K the
// launcher sets noise_std, and the reset rows get init_codebook's noise (the
// official _tile adds it to the repeated rows). Dead codes keep their decayed
// sum and count. Indices >= K match no code and are ignored.
//
// Entry points (one update = code_counts, code_rows, ema_update[_vec4]):
// - code_counts: one invocation per code counts the rows that picked it
//   (count_b, the batch_counts output).
// - code_rows: one invocation per code lists its rows, in row order, into its
//   segment offsets[k] .. offsets[k+1] of `rows` (offsets[k] = counts of the
//   codes below k, summed by the invocation itself; offsets[K] = rows with a
//   valid index). A counting sort without atomics: O(K N) index reads in all.
// - ema_update / ema_update_vec4 (D % 4 == 0): one invocation per (code, 1 or
//   4 dims) adds its code's rows of x in segment order, so sum_b is
//   deterministic, and applies the EMA and the reset. Results go to fresh
//   buffers (no invocation reads what another writes).
// (An earlier single-pass version, every (code, dims) invocation scanning all
// N indices, was O(K N D / 4): 2.2 s on lavapipe at N 15360, D 512, K 512.)
// - init_codebook: codebook = code_sum = x[k mod N] (the first batch's rows),
//   plus, when N < K, Gaussian noise of std `noise_std` (Box-Muller from
//   counters offset + 2 (k D + j) and + 1) so repeated rows differ. The
//   launcher fills code_count with ones.

//! include common/index.wgsl
//! include common/rng.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

struct Params {
    n: u32,
    k: u32,
    d: u32,
    seed: u32,
    offset: u32,
    mu: f32,
    threshold: f32,
    noise_std: f32,
    first_rows: u32,
}

@group(0) @binding(0) var<uniform> p: Params;

// code_counts
@group(0) @binding(1) var<storage, read> cc_idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> cc_counts: array<u32>;

// code_rows
@group(0) @binding(1) var<storage, read> cr_idx: array<u32>;
@group(0) @binding(2) var<storage, read> cr_counts: array<u32>;
@group(0) @binding(3) var<storage, read_write> cr_rows: array<u32>;
@group(0) @binding(4) var<storage, read_write> cr_offsets: array<u32>;

// ema_update (scalar) and ema_update_vec4
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> rows: array<u32>;
@group(0) @binding(3) var<storage, read> offsets: array<u32>;
@group(0) @binding(4) var<storage, read> sum_in: array<f32>;
@group(0) @binding(4) var<storage, read> sum_in4: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> count_in: array<f32>;
@group(0) @binding(6) var<storage, read_write> sum_out: array<f32>;
@group(0) @binding(6) var<storage, read_write> sum_out4: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> count_out: array<f32>;
@group(0) @binding(8) var<storage, read_write> codebook_out: array<f32>;
@group(0) @binding(8) var<storage, read_write> codebook_out4: array<vec4<f32>>;

// init_codebook
@group(0) @binding(1) var<storage, read> init_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> init_codebook_out: array<f32>;
@group(0) @binding(3) var<storage, read_write> init_sum_out: array<f32>;

const PI: f32 = 3.14159265358979;

@compute @workgroup_size(WG)
fn code_counts(ids: FlatIds) {
    let k = flat_id(ids);
    if k >= p.k {
        return;
    }
    var cnt = 0u;
    for (var r = 0u; r < p.n; r++) {
        cnt += select(0u, 1u, cc_idx[r] == k);
    }
    cc_counts[k] = cnt;
}

@compute @workgroup_size(WG)
fn code_rows(ids: FlatIds) {
    let k = flat_id(ids);
    if k >= p.k {
        return;
    }
    var at = 0u;
    for (var j = 0u; j < k; j++) {
        at += cr_counts[j];
    }
    cr_offsets[k] = at;
    if k == p.k - 1u {
        cr_offsets[p.k] = at + cr_counts[k];
    }
    for (var r = 0u; r < p.n; r++) {
        if cr_idx[r] == k {
            cr_rows[at] = r;
            at += 1u;
        }
    }
}

// The batch row dead code k is reset to.
fn reset_row(k: u32) -> u32 {
    if p.first_rows != 0u {
        return k % p.n;
    }
    return random_bits(p.seed, p.offset + k) % p.n;
}

// Gaussian noise of std noise_std for element i = k D + j of the codebook
// (Box-Muller from counters offset + 2 i and + 1); 0 when noise_std is 0.
fn tile_noise(i: u32) -> f32 {
    if p.noise_std == 0.0 {
        return 0.0;
    }
    let c = p.offset + 2u * i;
    let u1 = uniform_of(random_bits(p.seed, c));
    let u2 = uniform_of(random_bits(p.seed, c + 1u));
    // cos(2 pi u2) as -cos(2 pi (u2 - 1/2)): the argument stays in [-pi, pi],
    // where GPU cosines are accurate.
    return p.noise_std * sqrt(-2.0 * log(u1)) * -cos(2.0 * PI * (u2 - 0.5));
}

// The new EMA count of code k from its segment length.
fn new_count(k: u32, cnt: u32) -> f32 {
    return p.mu * count_in[k] + (1.0 - p.mu) * f32(cnt);
}

@compute @workgroup_size(WG)
fn ema_update(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.k * p.d {
        return;
    }
    let j = i % p.d;
    let k = i / p.d;
    let start = offsets[k];
    let end = offsets[k + 1u];
    var s = 0.0;
    for (var q = start; q < end; q++) {
        s += x[rows[q] * p.d + j];
    }
    let c_new = new_count(k, end - start);
    if j == 0u {
        count_out[k] = c_new;
    }
    let s_new = p.mu * sum_in[i] + (1.0 - p.mu) * s;
    sum_out[i] = s_new;
    if c_new >= p.threshold {
        codebook_out[i] = s_new / c_new;
    } else {
        codebook_out[i] = x[reset_row(k) * p.d + j] + tile_noise(i);
    }
}

@compute @workgroup_size(WG)
fn ema_update_vec4(ids: FlatIds) {
    let d4 = p.d / 4u;
    let i = flat_id(ids);
    if i >= p.k * d4 {
        return;
    }
    let j = i % d4;
    let k = i / d4;
    let start = offsets[k];
    let end = offsets[k + 1u];
    var s = vec4<f32>(0.0);
    for (var q = start; q < end; q++) {
        s += x4[rows[q] * d4 + j];
    }
    let c_new = new_count(k, end - start);
    if j == 0u {
        count_out[k] = c_new;
    }
    let s_new = p.mu * sum_in4[i] + (1.0 - p.mu) * s;
    sum_out4[i] = s_new;
    if c_new >= p.threshold {
        codebook_out4[i] = s_new / c_new;
    } else {
        let e = k * p.d + 4u * j;
        let noise = vec4<f32>(tile_noise(e), tile_noise(e + 1u), tile_noise(e + 2u), tile_noise(e + 3u));
        codebook_out4[i] = x4[reset_row(k) * d4 + j] + noise;
    }
}

@compute @workgroup_size(WG)
fn init_codebook(ids: FlatIds) {
    let i = flat_id(ids);
    if i >= p.k * p.d {
        return;
    }
    let j = i % p.d;
    let k = i / p.d;
    // The launcher sets noise_std only when N < K.
    let v = init_x[(k % p.n) * p.d + j] + tile_noise(i);
    init_codebook_out[i] = v;
    init_sum_out[i] = v;
}
