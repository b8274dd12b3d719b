//! Launchers for `kernels/vq_ema.wgsl`: the EMA codebook of InterCode's
//! residual VQ (SPEC §4, the official `QuantizeEMAReset`), i.e. the codebook
//! initialisation from the first batch, the EMA update with dead-code reset,
//! and the host-side quantize dropout of the residual VQ. No autograd: the
//! codebook is state, updated outside the tape.
//!
//! Dead codes (EMA count below the threshold after the update) are reset to
//! rows of the current batch (`DeadCodeReset`): by default chosen by the
//! device RNG, code k taking row bits(seed, offset + k) mod N (the generator
//! of `ops::gumbel`), so one update uses counters offset .. offset + K; or,
//! as the official code does, row k mod N. The initialisation, and the
//! official reset when N < K, use counters offset .. offset + 2 K D (noise
//! on repeated rows).

use crate::nn::HostRng;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("vq_ema.wgsl");
const WORKGROUP: u32 = 64;

/// The official code's decay (mu) and dead-code threshold on the EMA count.
pub const DEFAULT_DECAY: f32 = 0.99;
/// A code whose EMA count falls below this is reset to a batch row.
pub const DEFAULT_DEAD_THRESHOLD: f32 = 1.0;

/// Which batch rows dead codes are reset to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeadCodeReset {
    /// Ours: code k takes row bits(seed, offset + k) mod N, so the resets
    /// spread over all clips of the batch.
    #[default]
    Random,
    /// The official `QuantizeEMAReset.update_codebook`: `_tile(x)[:K]`, code
    /// k takes row k mod N (the first K rows, i.e. the frames of the
    /// batch's first K / T clips), with Gaussian noise of std 0.01 / sqrt(D)
    /// when N < K (the tile's copies).
    FirstRows,
}

impl crate::choice::Choice for DeadCodeReset {
    const ALL: &'static [DeadCodeReset] = &[DeadCodeReset::Random, DeadCodeReset::FirstRows];
    const WHAT: &'static str = "a dead-code reset";

    fn name(self) -> &'static str {
        match self {
            DeadCodeReset::Random => "random",
            DeadCodeReset::FirstRows => "official",
        }
    }
}

#[cfg(feature = "models")]
crate::serde_by_name!(DeadCodeReset);

impl DeadCodeReset {
    /// What a report says of it.
    pub fn describe(self) -> &'static str {
        match self {
            DeadCodeReset::Random => "random (ours)",
            DeadCodeReset::FirstRows => "the first K (official)",
        }
    }
}

/// The std of the noise on a repeated batch row (the official `_tile`): 0
/// when the batch has at least K rows.
fn tile_noise_std(n: usize, k: usize, d: usize) -> f32 {
    if n < k {
        0.01 / (d as f32).sqrt()
    } else {
        0.0
    }
}

/// Codebook state: codebook `[K, D]`, code_sum `[K, D]` and code_count `[K]`
/// (the EMAs of the per-code row sums and counts).
#[derive(Clone, Debug)]
pub struct EmaCodebook {
    /// The codes, [K, D].
    pub codebook: Tensor,
    /// EMA of the rows assigned to each code, [K, D].
    pub code_sum: Tensor,
    /// EMA of each code's assignment count, `[K]`.
    pub code_count: Tensor,
}

/// The result of one update: the new state, and how many batch rows picked
/// each code (u32 `[K]`; for perplexity and usage statistics).
pub struct EmaUpdate {
    /// The state after the update.
    pub state: EmaCodebook,
    /// Rows of this batch that picked each code (u32, `[K]`).
    pub batch_counts: Tensor,
}

crate::params! {
    /// Parameters of every entry point of `kernels/vq_ema.wgsl`.
    pub(crate) struct VqEmaParams = Params {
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
}

const CODE_COUNTS: Kernel<VqEmaParams> = Kernel::new(SOURCE, "code_counts");
const CODE_ROWS: Kernel<VqEmaParams> = Kernel::new(SOURCE, "code_rows");
const EMA_UPDATE: Kernel<VqEmaParams> = Kernel::new(SOURCE, "ema_update");
const EMA_UPDATE_VEC4: Kernel<VqEmaParams> = Kernel::new(SOURCE, "ema_update_vec4");
const INIT_CODEBOOK: Kernel<VqEmaParams> = Kernel::new(SOURCE, "init_codebook");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    CODE_COUNTS.info(),
    CODE_ROWS.info(),
    EMA_UPDATE.info(),
    EMA_UPDATE_VEC4.info(),
    INIT_CODEBOOK.info(),
];

#[allow(clippy::too_many_arguments)]
fn params(
    n: usize,
    k: usize,
    d: usize,
    seed: u32,
    offset: u32,
    mu: f32,
    threshold: f32,
    noise_std: f32,
    reset: DeadCodeReset,
) -> VqEmaParams {
    VqEmaParams {
        n: n as u32,
        k: k as u32,
        d: d as u32,
        seed,
        offset,
        mu,
        threshold,
        noise_std,
        first_rows: (reset == DeadCodeReset::FirstRows) as u32,
    }
}

fn check_rows(op: &str, x: &Tensor) -> Result<(usize, usize)> {
    x.expect_dtype(op, "x", DType::F32)?;
    if x.rank() != 2 || x.shape()[0] == 0 || x.shape()[1] == 0 {
        return Err(shape_err(
            op,
            format!("x {:?} must be [N, D] with N, D >= 1", x.shape()),
        ));
    }
    Ok((x.shape()[0], x.shape()[1]))
}

/// The state after the first batch x [N, D] for a codebook of `k` codes:
/// `codebook[k] = x[k mod N]` (plus Gaussian noise of std 0.01 / sqrt(D) on
/// every row when N < K, as the official code's `_tile`), code_sum = the
/// codebook, code_count = 1.
pub fn init_codebook(x: &Tensor, k: usize, seed: u32, offset: u32) -> Result<EmaCodebook> {
    let op = format!("vq init_codebook x {:?} codes {k}", x.shape());
    let (n, d) = check_rows(&op, x)?;
    if k == 0 {
        return Err(shape_err(&op, "the codebook needs at least one code"));
    }
    if k * d > u32::MAX as usize / 2 || n * d > u32::MAX as usize {
        return Err(shape_err(&op, "too large for 32-bit indexing"));
    }
    let ctx = x.ctx();
    let codebook = Tensor::empty(ctx, &[k, d], DType::F32);
    let code_sum = Tensor::empty(ctx, &[k, d], DType::F32);
    let noise_std = tile_noise_std(n, k, d);
    ctx.launch(&INIT_CODEBOOK)
        .label(&op)
        .params(&params(
            n,
            k,
            d,
            seed,
            offset,
            0.0,
            0.0,
            noise_std,
            DeadCodeReset::Random,
        ))
        .bind(&[x.buffer(), codebook.buffer(), code_sum.buffer()])
        .grid(grid_1d(((k * d) as u32).div_ceil(WORKGROUP)))?;
    Ok(EmaCodebook {
        codebook,
        code_sum,
        code_count: Tensor::full(ctx, 1.0, &[k]),
    })
}

/// One EMA step with batch rows x `[N, D]` assigned to codes `indices` `[N]`
/// (u32; values >= K are ignored):
/// code_sum <- decay * code_sum + (1 - decay) * onehot^T x, code_count
/// likewise with the counts; codes whose new count is >= `threshold` become
/// code_sum / code_count, the others are reset to a row of x chosen by
/// `reset` (their sum and count keep decaying).
#[allow(clippy::too_many_arguments)]
pub fn ema_update(
    state: &EmaCodebook,
    x: &Tensor,
    indices: &Tensor,
    decay: f32,
    threshold: f32,
    reset: DeadCodeReset,
    seed: u32,
    offset: u32,
) -> Result<EmaUpdate> {
    let op = format!(
        "vq ema_update x {:?} indices {:?} codebook {:?}",
        x.shape(),
        indices.shape(),
        state.codebook.shape()
    );
    let (n, d) = check_rows(&op, x)?;
    indices.expect_dtype(&op, "indices", DType::U32)?;
    if indices.shape() != [n] {
        return Err(shape_err(
            &op,
            format!("indices {:?} must be [N] = [{n}]", indices.shape()),
        ));
    }
    let cs = state.codebook.shape();
    if cs.len() != 2 || cs[1] != d || cs[0] == 0 {
        return Err(shape_err(
            &op,
            format!("the codebook {cs:?} must be [K, D] with D = {d}"),
        ));
    }
    let k = cs[0];
    if state.code_sum.shape() != cs || state.code_count.shape() != [k] {
        return Err(shape_err(
            &op,
            format!(
                "code_sum {:?} must be {cs:?} and code_count {:?} must be [{k}]",
                state.code_sum.shape(),
                state.code_count.shape()
            ),
        ));
    }
    for (name, t) in [
        ("codebook", &state.codebook),
        ("code_sum", &state.code_sum),
        ("code_count", &state.code_count),
    ] {
        t.expect_dtype(&op, name, DType::F32)?;
    }
    if !(0.0..=1.0).contains(&decay) {
        return Err(shape_err(&op, format!("decay {decay} must be in [0, 1]")));
    }
    if k * d > u32::MAX as usize || n * d > u32::MAX as usize {
        return Err(shape_err(&op, "too large for 32-bit indexing"));
    }
    let ctx = x.ctx();
    let next = EmaCodebook {
        codebook: Tensor::empty(ctx, &[k, d], DType::F32),
        code_sum: Tensor::empty(ctx, &[k, d], DType::F32),
        code_count: Tensor::empty(ctx, &[k], DType::F32),
    };
    let batch_counts = Tensor::empty(ctx, &[k], DType::U32);
    let rows = Tensor::empty(ctx, &[n], DType::U32);
    let offsets = Tensor::empty(ctx, &[k + 1], DType::U32);
    let noise_std = match reset {
        DeadCodeReset::Random => 0.0,
        DeadCodeReset::FirstRows => tile_noise_std(n, k, d),
    };
    let params = params(n, k, d, seed, offset, decay, threshold, noise_std, reset);
    let per_code = grid_1d((k as u32).div_ceil(WORKGROUP));
    ctx.launch(&CODE_COUNTS)
        .label(&format!("{op} (counts)"))
        .params(&params)
        .bind(&[indices.buffer(), batch_counts.buffer()])
        .grid(per_code)?;
    ctx.launch(&CODE_ROWS)
        .label(&format!("{op} (rows by code)"))
        .params(&params)
        .bind(&[
            indices.buffer(),
            batch_counts.buffer(),
            rows.buffer(),
            offsets.buffer(),
        ])
        .grid(per_code)?;
    let (kernel, lanes) = if d.is_multiple_of(4) {
        (&EMA_UPDATE_VEC4, k * d / 4)
    } else {
        (&EMA_UPDATE, k * d)
    };
    ctx.launch(kernel)
        .label(&op)
        .params(&params)
        .bind(&[
            x.buffer(),
            rows.buffer(),
            offsets.buffer(),
            state.code_sum.buffer(),
            state.code_count.buffer(),
            next.code_sum.buffer(),
            next.code_count.buffer(),
            next.codebook.buffer(),
        ])
        .grid(grid_1d((lanes as u32).div_ceil(WORKGROUP)))?;
    Ok(EmaUpdate {
        state: next,
        batch_counts,
    })
}

/// Quantize dropout of the residual VQ (the official `ResidualVQ`): how many
/// of the `q_layers` quantizers run for this batch. With probability `p`
/// only layers 0..=c run, c uniform in 0..q_layers; otherwise all of them.
/// Always draws two uniforms from `rng` (u_drop, then u_layer), so the
/// stream advances the same whatever the outcome.
pub fn quantize_dropout_cutoff(rng: &mut HostRng, q_layers: usize, p: f64) -> usize {
    let u_drop = rng.uniform();
    let u_layer = rng.uniform();
    if q_layers == 0 || u_drop >= p {
        return q_layers;
    }
    ((u_layer * q_layers as f64) as usize).min(q_layers - 1) + 1
}
