//! Launchers for `kernels/gumbel.wgsl`: a counter-based RNG on the device
//! (seed and offset; element i uses counter offset + i, so equal seed and
//! offset give equal draws) and Gumbel sampling. The exact generator is
//! documented in the kernel header and re-implemented independently in
//! `latentact_reference::gumbel`. Callers that draw repeatedly should advance
//! `offset` by the number of elements drawn (or change the seed).

use std::sync::Arc;

use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::ops::BenchCase;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, Context, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("gumbel.wgsl");
const WORKGROUP: u32 = 64;

crate::params! {
    /// Parameters of every entry point of `kernels/gumbel.wgsl`.
    pub(crate) struct GumbelParams = Params {
        // Elements (fill) or rows (row kernels).
        n: u32,
        // Row length (row kernels).
        k: u32,
        seed: u32,
        offset: u32,
        tau: f32,
        // gumbel_softmax_rows: 1 for the one-hot output.
        hard: u32,
        // gumbel_softmax_rows: 0 the generator's noise, 1 Gumbel noise from
        // noise_in, 2 uniforms from noise_in.
        noise: u32,
        _pad1: u32,
    }
}

const UNIFORM_FILL: Kernel<GumbelParams> = Kernel::new(SOURCE, "uniform_fill");
const GUMBEL_FILL: Kernel<GumbelParams> = Kernel::new(SOURCE, "gumbel_fill");
const MAX_ROWS: Kernel<GumbelParams> = Kernel::new(SOURCE, "gumbel_max_rows");
const SOFTMAX_ROWS: Kernel<GumbelParams> = Kernel::new(SOURCE, "gumbel_softmax_rows");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    UNIFORM_FILL.info(),
    GUMBEL_FILL.info(),
    MAX_ROWS.info(),
    SOFTMAX_ROWS.info(),
];

fn params(n: usize, k: usize, seed: u32, offset: u32, tau: f32, hard: bool) -> GumbelParams {
    GumbelParams {
        n: n as u32,
        k: k as u32,
        seed,
        offset,
        tau,
        hard: hard as u32,
        noise: 0,
        _pad1: 0,
    }
}

/// What a caller-given noise tensor of `gumbel_softmax_given` holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GivenNoise {
    /// Gumbel(0, 1) samples g, used as they are.
    Gumbel,
    /// Uniforms u in (0, 1), turned into g = -log(-log u) on the device (u
    /// is clamped into [2^-24, 1 - 2^-24] first, so 0 and 1 give finite g).
    Uniform,
}

fn fill(
    ctx: &Arc<Context>,
    kernel: &Kernel<GumbelParams>,
    shape: &[usize],
    seed: u32,
    offset: u32,
) -> Result<Tensor> {
    let entry = kernel.entry;
    let out = Tensor::empty(ctx, shape, DType::F32);
    let n = out.numel();
    if n > u32::MAX as usize {
        return Err(shape_err(
            entry,
            format!("{shape:?} is too large for 32-bit counters"),
        ));
    }
    ctx.launch(kernel)
        .label(&format!("{entry} {shape:?} seed {seed} offset {offset}"))
        .params(&params(n, 0, seed, offset, 1.0, false))
        .bind(&[out.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

/// Uniforms strictly inside (0, 1) (in [2^-24, 1 - 2^-24]) for counters
/// offset .. offset + n: the building block for dropout masks.
pub fn uniform(ctx: &Arc<Context>, n: usize, seed: u32, offset: u32) -> Result<Tensor> {
    fill(ctx, &UNIFORM_FILL, &[n], seed, offset)
}

/// Gumbel(0, 1) noise of any shape, element i from counter offset + i.
pub fn gumbel_noise(ctx: &Arc<Context>, shape: &[usize], seed: u32, offset: u32) -> Result<Tensor> {
    fill(ctx, &GUMBEL_FILL, shape, seed, offset)
}

fn check_rows(op: &str, logits: &Tensor, tau: f32) -> Result<(usize, usize)> {
    logits.expect_dtype(op, "logits", DType::F32)?;
    if logits.rank() != 2 || logits.shape()[1] == 0 {
        return Err(shape_err(
            op,
            format!(
                "logits {:?} must be [N, K] with K >= 1 (reshape first)",
                logits.shape()
            ),
        ));
    }
    if !(tau > 0.0 && tau.is_finite()) {
        return Err(shape_err(
            op,
            format!("tau = {tau} must be positive and finite"),
        ));
    }
    if logits.numel() > u32::MAX as usize {
        return Err(shape_err(
            op,
            format!("logits {:?} too large for 32-bit counters", logits.shape()),
        ));
    }
    Ok((logits.shape()[0], logits.shape()[1]))
}

/// One sample per row of logits [N, K]: argmax_j (logits / tau + g_j), i.e.
/// a draw from Categorical(softmax(logits / tau)); indices `[N]` (u32). Noise
/// for element (r, j) uses counter offset + r*K + j.
pub fn gumbel_max_sample(logits: &Tensor, tau: f32, seed: u32, offset: u32) -> Result<Tensor> {
    let op = format!(
        "gumbel_max_sample logits {:?} tau {tau} seed {seed} offset {offset}",
        logits.shape()
    );
    let (n, k) = check_rows(&op, logits, tau)?;
    let ctx = logits.ctx();
    let idx = Tensor::empty(ctx, &[n], DType::U32);
    ctx.launch(&MAX_ROWS)
        .label(&op)
        .params(&params(n, k, seed, offset, tau, false))
        .bind(&[logits.buffer(), idx.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(idx)
}

/// PyTorch's `gumbel_softmax`: y = softmax((logits + g) / tau) per row of
/// [N, K]; with `hard`, the one-hot of its argmax (a draw from
/// Categorical(softmax(logits)), whatever tau is). The straight-through
/// estimator (y_hard - y_soft.detach() + y_soft) is assembled by autograd
/// from the soft and hard outputs of the same seed and offset.
pub fn gumbel_softmax(
    logits: &Tensor,
    tau: f32,
    seed: u32,
    offset: u32,
    hard: bool,
) -> Result<Tensor> {
    let op = format!(
        "gumbel_softmax logits {:?} tau {tau} seed {seed} offset {offset} hard {hard}",
        logits.shape()
    );
    let (n, k) = check_rows(&op, logits, tau)?;
    let ctx = logits.ctx();
    let y = Tensor::empty(ctx, &[n, k], DType::F32);
    ctx.launch(&SOFTMAX_ROWS)
        .label(&op)
        .params(&params(n, k, seed, offset, tau, hard))
        // The generator path binds the logits in the noise slot (unread).
        .bind(&[logits.buffer(), y.buffer(), logits.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(y)
}

/// `gumbel_softmax` with the noise given by the caller, for reproducing a
/// sample exactly (against another framework, or in a test): y =
/// softmax((logits + g) / tau) per row of [N, K], or its one-hot argmax with
/// `hard`, where `noise` (the logits' shape) holds g itself or uniforms u
/// with g = -log(-log u) (see `GivenNoise`).
pub fn gumbel_softmax_given(
    logits: &Tensor,
    noise: &Tensor,
    kind: GivenNoise,
    tau: f32,
    hard: bool,
) -> Result<Tensor> {
    let op = format!(
        "gumbel_softmax logits {:?} noise {:?} ({kind:?}) tau {tau} hard {hard}",
        logits.shape(),
        noise.shape()
    );
    let (n, k) = check_rows(&op, logits, tau)?;
    noise.expect_dtype(&op, "noise", DType::F32)?;
    if noise.shape() != logits.shape() {
        return Err(shape_err(
            &op,
            format!(
                "noise {:?} must have the shape of the logits {:?}",
                noise.shape(),
                logits.shape()
            ),
        ));
    }
    let ctx = logits.ctx();
    let y = Tensor::empty(ctx, &[n, k], DType::F32);
    let p = GumbelParams {
        noise: match kind {
            GivenNoise::Gumbel => 1,
            GivenNoise::Uniform => 2,
        },
        ..params(n, k, 0, 0, tau, hard)
    };
    ctx.launch(&SOFTMAX_ROWS)
        .label(&op)
        .params(&p)
        .bind(&[logits.buffer(), y.buffer(), noise.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(y)
}

/// The caller's noise of a `kernel run` gumbel_softmax: input `noise`
/// (Gumbel samples) or `uniform` (uniforms in (0, 1)), not both, and then
/// no seed or offset; None for the generator.
pub fn given_noise<'a>(
    noise: Option<&'a Tensor>,
    uniform: Option<&'a Tensor>,
    attrs: &Attrs,
) -> Result<Option<(&'a Tensor, GivenNoise)>> {
    let given = match (noise, uniform) {
        (Some(_), Some(_)) => {
            return Err(shape_err(
                "gumbel_softmax",
                "give the noise as either input \"noise\" (Gumbel samples) or \"uniform\" (uniforms), not both",
            ))
        }
        (Some(g), None) => Some((g, GivenNoise::Gumbel)),
        (None, Some(u)) => Some((u, GivenNoise::Uniform)),
        (None, None) => None,
    };
    if given.is_some() {
        for k in ["seed", "offset"] {
            if attrs.get(k).is_some() {
                return Err(shape_err(
                    "gumbel_softmax",
                    format!(
                        "attribute {k} is for the generator's noise; this call gives its own noise"
                    ),
                ));
            }
        }
    }
    Ok(given)
}

fn rng_attrs(attrs: &Attrs) -> Result<(f32, u32, u32)> {
    Ok((
        attrs.f32_or("tau", 1.0)?,
        attrs.u32_or("seed", 0)?,
        attrs.u32_or("offset", 0)?,
    ))
}

/// `latentact kernel run gumbel_max` (registered in the op table, src/op_table.rs).
pub const GUMBEL_MAX_OP: KernelOp = KernelOp {
    name: "gumbel_max",
    about: "indices [N] (u32) = argmax_j(logits/tau + Gumbel noise), a sample of softmax(logits/tau); input logits [N,K]; attrs tau (1), seed (0), offset (0)",
    run: |inp: &Inputs, attrs: &Attrs| {
        let (tau, seed, offset) = rng_attrs(attrs)?;
        let idx = gumbel_max_sample(inp.get("gumbel_max", "logits")?, tau, seed, offset)?;
        Ok(vec![("indices".into(), idx)])
    },
};

/// `latentact kernel run gumbel_softmax` (registered in the op table, src/op_table.rs).
pub const GUMBEL_SOFTMAX_OP: KernelOp = KernelOp {
    name: "gumbel_softmax",
    about: "y [N,K] = softmax((logits + g)/tau), or its one-hot argmax with hard (PyTorch's gumbel_softmax); input logits [N,K], and optionally the noise: noise [N,K] (Gumbel samples g) or uniform [N,K] (u in (0,1), g = -log(-log u)); without them g comes from the generator: attrs seed (0), offset (0); attrs tau (1), hard (false)",
    run: |inp: &Inputs, attrs: &Attrs| {
        let logits = inp.get("gumbel_softmax", "logits")?;
        let (tau, hard) = (attrs.f32_or("tau", 1.0)?, attrs.bool("hard")?);
        let y = match given_noise(inp.opt("noise"), inp.opt("uniform"), attrs)? {
            Some((g, kind)) => gumbel_softmax_given(logits, g, kind, tau, hard)?,
            None => gumbel_softmax(
                logits,
                tau,
                attrs.u32_or("seed", 0)?,
                attrs.u32_or("offset", 0)?,
                hard,
            )?,
        };
        Ok(vec![("y".into(), y)])
    },
};

/// The paper preset's code sampling: 960 rows (batch 32 x T 30) over K = 512
/// codes, tau 0.5.
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (n, k) = (960, 512);
    let logits = Tensor::full(ctx, 0.5, &[n, k]);
    let l2 = logits.clone();
    let l3 = logits.clone();
    let u3 = Tensor::full(ctx, 0.25, &[n, k]);
    let mut offset = 0u32;
    let mut offset2 = 0u32;
    Ok(vec![
        BenchCase {
            name: "gumbel/max_sample".into(),
            shape: vec![n, k],
            flops: None,
            bytes: None,
            run: Box::new(move || {
                offset = offset.wrapping_add((n * k) as u32);
                gumbel_max_sample(&logits, 0.5, 7, offset).map(|_| ())
            }),
        },
        BenchCase {
            name: "gumbel/softmax_given_uniform".into(),
            shape: vec![n, k],
            flops: None,
            bytes: None,
            run: Box::new(move || {
                gumbel_softmax_given(&l3, &u3, GivenNoise::Uniform, 0.5, false).map(|_| ())
            }),
        },
        BenchCase {
            name: "gumbel/softmax".into(),
            shape: vec![n, k],
            flops: None,
            bytes: None,
            run: Box::new(move || {
                offset2 = offset2.wrapping_add((n * k) as u32);
                gumbel_softmax(&l2, 0.5, 7, offset2, false).map(|_| ())
            }),
        },
    ])
}
