//! Launchers for `kernels/diffusion.wgsl`: standard normal noise from the
//! device RNG, the forward process q_sample with a timestep per row, and the
//! fused reverse step (DDPM posterior or DDIM, with classifier-free
//! guidance). The definitions are in the kernel header and, independently,
//! in `latentact_reference::diffusion`. The schedule and the step
//! coefficients come from `crate::diffusion`.
//!
//! None of these ops has a backward: the denoiser is trained on its predicted
//! x0, so x_t enters the tape as a constant and sampling runs without
//! gradients.

use std::sync::Arc;

use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::ops::BenchCase;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, Context, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("diffusion.wgsl");
const WORKGROUP: u32 = 64;

crate::params! {
    /// Parameters of every entry point of `kernels/diffusion.wgsl`.
    pub(crate) struct DiffusionParams = Params {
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
}

const NORMAL_FILL: Kernel<DiffusionParams> = Kernel::new(SOURCE, "normal_fill");
const Q_SAMPLE: Kernel<DiffusionParams> = Kernel::new(SOURCE, "q_sample");
const SAMPLER_STEP: Kernel<DiffusionParams> = Kernel::new(SOURCE, "sampler_step");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] =
    &[NORMAL_FILL.info(), Q_SAMPLE.info(), SAMPLER_STEP.info()];

/// Where the Gaussian noise of an op comes from.
#[derive(Clone, Copy, Debug)]
pub enum Noise<'a> {
    /// The device RNG: element i uses counters offset + 2i and offset + 2i + 1
    /// of stream `seed` (advance the offset by twice the element count).
    Generator {
        /// The stream.
        seed: u32,
        /// The first counter.
        offset: u32,
    },
    /// The caller's standard normals, one per element (for reproducing a
    /// computation elsewhere, or in tests).
    Given(&'a Tensor),
}

/// The coefficients of one reverse step, x_prev = c_x0 x0 + c_xt x_t + sigma z
/// (`crate::diffusion::NoiseSchedule` derives them for DDPM and DDIM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCoefs {
    /// The weight of the predicted x0.
    pub c_x0: f32,
    /// The weight of x_t.
    pub c_xt: f32,
    /// The standard deviation of the added noise (0: deterministic).
    pub sigma: f32,
}

/// The largest element count whose two counters per element stay distinct.
const MAX_DRAW: usize = (u32::MAX / 2) as usize;

fn check_size(op: &str, n: usize) -> Result<()> {
    if n > MAX_DRAW {
        return Err(shape_err(
            op,
            format!("{n} elements are too many for 32-bit counters (two per element)"),
        ));
    }
    Ok(())
}

/// (noise mode, given buffer) of `noise`, checked against `like`; the
/// generator path binds `like` in the unread noise slot.
fn noise_binding<'a>(
    op: &str,
    noise: &Noise<'a>,
    like: &'a Tensor,
) -> Result<(u32, u32, u32, &'a Tensor)> {
    match *noise {
        Noise::Generator { seed, offset } => Ok((0, seed, offset, like)),
        Noise::Given(z) => {
            z.expect_dtype(op, "noise", DType::F32)?;
            if z.numel() != like.numel() {
                return Err(shape_err(
                    op,
                    format!(
                        "noise {:?} must have {} elements, as {:?}",
                        z.shape(),
                        like.numel(),
                        like.shape()
                    ),
                ));
            }
            Ok((1, 0, 0, z))
        }
    }
}

/// Standard normals of any shape; element i from counters offset + 2i and
/// offset + 2i + 1 of `seed`.
pub fn normal(ctx: &Arc<Context>, shape: &[usize], seed: u32, offset: u32) -> Result<Tensor> {
    let out = Tensor::empty(ctx, shape, DType::F32);
    let n = out.numel();
    check_size("normal", n)?;
    ctx.launch(&NORMAL_FILL)
        .label(&format!("normal {shape:?} seed {seed} offset {offset}"))
        .params(&DiffusionParams {
            n: n as u32,
            seed,
            offset,
            ..Default::default()
        })
        .bind(&[out.buffer()])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

/// The forward process: x_t = sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε per row of
/// `x0` [B, ...], with `t` the rows' timesteps (`u32 [B]`) and `table` the
/// schedule's coefficients [steps, 2] = (sqrt(ᾱ_t), sqrt(1 - ᾱ_t))
/// (`NoiseSchedule::q_table`). A t beyond the table is clamped to its last
/// row.
pub fn q_sample(x0: &Tensor, t: &Tensor, table: &Tensor, noise: Noise) -> Result<Tensor> {
    let op = format!(
        "q_sample x0 {:?} t {:?} table {:?}",
        x0.shape(),
        t.shape(),
        table.shape()
    );
    x0.expect_dtype(&op, "x0", DType::F32)?;
    t.expect_dtype(&op, "t", DType::U32)?;
    table.expect_dtype(&op, "table", DType::F32)?;
    if x0.rank() == 0 || t.rank() != 1 || t.shape()[0] != x0.shape()[0] {
        return Err(shape_err(
            &op,
            "t must be [B], one timestep per row of x0 [B, ...]",
        ));
    }
    if table.rank() != 2 || table.shape()[1] != 2 || table.shape()[0] == 0 {
        return Err(shape_err(&op, "table must be [steps, 2] with steps >= 1"));
    }
    let n = x0.numel();
    check_size(&op, n)?;
    let (mode, seed, offset, z) = noise_binding(&op, &noise, x0)?;
    let ctx = x0.ctx();
    let out = Tensor::empty(ctx, x0.shape(), DType::F32);
    if n == 0 {
        return Ok(out);
    }
    ctx.launch(&Q_SAMPLE)
        .label(&op)
        .params(&DiffusionParams {
            n: n as u32,
            d: (n / x0.shape()[0]) as u32,
            seed,
            offset,
            noise: mode,
            steps: table.shape()[0] as u32,
            ..Default::default()
        })
        .bind(&[
            x0.buffer(),
            t.buffer(),
            table.buffer(),
            z.buffer(),
            out.buffer(),
        ])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

/// One reverse step: x_prev = c_x0 x0 + c_xt x_t + sigma z, with x0 =
/// `x0_cond`, or with `guided = Some((x0_uncond, s))` the classifier-free
/// combination x0 = uncond + s (cond - uncond). With sigma = 0 no noise is
/// drawn or read.
pub fn sampler_step(
    x_t: &Tensor,
    x0_cond: &Tensor,
    guided: Option<(&Tensor, f32)>,
    coefs: StepCoefs,
    noise: Noise,
) -> Result<Tensor> {
    let op = format!("sampler_step x_t {:?} {coefs:?}", x_t.shape());
    x_t.expect_dtype(&op, "x_t", DType::F32)?;
    x0_cond.expect_dtype(&op, "x0", DType::F32)?;
    let mut operands = vec![("x0", x0_cond)];
    if let Some((u, _)) = guided {
        u.expect_dtype(&op, "x0_uncond", DType::F32)?;
        operands.push(("x0_uncond", u));
    }
    for (name, a) in operands {
        if a.shape() != x_t.shape() {
            return Err(shape_err(
                &op,
                format!("{name} {:?} must have x_t's shape", a.shape()),
            ));
        }
    }
    let n = x_t.numel();
    check_size(&op, n)?;
    let (mode, seed, offset, z) = noise_binding(&op, &noise, x_t)?;
    let ctx = x_t.ctx();
    let out = Tensor::empty(ctx, x_t.shape(), DType::F32);
    if n == 0 {
        return Ok(out);
    }
    let (uncond, guidance) = guided.unwrap_or((x0_cond, 1.0));
    ctx.launch(&SAMPLER_STEP)
        .label(&op)
        .params(&DiffusionParams {
            n: n as u32,
            seed,
            offset,
            noise: mode,
            guided: guided.is_some() as u32,
            c_x0: coefs.c_x0,
            c_xt: coefs.c_xt,
            sigma: coefs.sigma,
            guidance,
            ..Default::default()
        })
        .bind(&[
            x_t.buffer(),
            x0_cond.buffer(),
            uncond.buffer(),
            z.buffer(),
            out.buffer(),
        ])
        .grid(grid_1d((n as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

fn generator(attrs: &Attrs) -> Result<Noise<'static>> {
    Ok(Noise::Generator {
        seed: attrs.u32_or("seed", 0)?,
        offset: attrs.u32_or("offset", 0)?,
    })
}

/// The caller's noise input `noise`, if given (and then no seed or offset).
pub(crate) fn given_or_generator<'a>(
    noise: Option<&'a Tensor>,
    attrs: &Attrs,
    op: &str,
) -> Result<Noise<'a>> {
    match noise {
        Some(z) => {
            for k in ["seed", "offset"] {
                if attrs.get(k).is_some() {
                    return Err(shape_err(
                        op,
                        format!(
                            "attribute {k} is for the generator; this call gives its own noise"
                        ),
                    ));
                }
            }
            Ok(Noise::Given(z))
        }
        None => generator(attrs),
    }
}

/// `latentact kernel run normal` (registered in the op table, src/op_table.rs).
pub const NORMAL_OP: KernelOp = KernelOp {
    name: "normal",
    about: "z = standard normals of attr shape (e.g. shape=4,3) from the device RNG (Box-Muller; element i uses counters offset+2i, offset+2i+1); attrs seed (0), offset (0)",
    run: |inp: &Inputs, attrs: &Attrs| {
        let shape = attrs
            .usize_list("shape")?
            .ok_or_else(|| shape_err("normal", "attribute shape is required"))?;
        let Noise::Generator { seed, offset } = generator(attrs)? else {
            unreachable!("generator() gives the generator")
        };
        Ok(vec![("z".into(), normal(&inp.ctx, &shape, seed, offset)?)])
    },
};

/// `latentact kernel run q_sample` (registered in the op table, src/op_table.rs).
pub const Q_SAMPLE_OP: KernelOp = KernelOp {
    name: "q_sample",
    about: "x_t = sqrt(ab_t) x0 + sqrt(1-ab_t) eps per row; inputs x0 [B,...], t [B] (integer timesteps), optionally noise (eps, x0's size; else from the RNG: attrs seed (0), offset (0)); attr steps (1000) of the cosine schedule",
    run: |inp: &Inputs, attrs: &Attrs| {
        let x0 = inp.get("q_sample", "x0")?;
        let t = inp.get("q_sample", "t")?;
        let steps = attrs.u32_or("steps", 1000)? as usize;
        let schedule = crate::diffusion::NoiseSchedule::cosine(steps)?;
        let table = schedule.q_table(&inp.ctx)?;
        let noise = given_or_generator(inp.opt("noise"), attrs, "q_sample")?;
        Ok(vec![("x_t".into(), q_sample(x0, t, &table, noise)?)])
    },
};

/// `latentact kernel run sampler_step` (registered in the op table, src/op_table.rs).
pub const SAMPLER_STEP_OP: KernelOp = KernelOp {
    name: "sampler_step",
    about: "x_prev = c_x0 x0 + c_xt x_t + sigma eps, x0 = uncond + guidance (x0 - uncond) when x0_uncond is given; inputs x_t, x0, optionally x0_uncond and noise (else from the RNG: attrs seed (0), offset (0)); attrs c_x0 (1), c_xt (0), sigma (0), guidance (1)",
    run: |inp: &Inputs, attrs: &Attrs| {
        let x_t = inp.get("sampler_step", "x_t")?;
        let x0 = inp.get("sampler_step", "x0")?;
        let coefs = StepCoefs {
            c_x0: attrs.f32_or("c_x0", 1.0)?,
            c_xt: attrs.f32_or("c_xt", 0.0)?,
            sigma: attrs.f32_or("sigma", 0.0)?,
        };
        let guidance = attrs.f32_or("guidance", 1.0)?;
        let guided = inp.opt("x0_uncond").map(|u| (u, guidance));
        let noise = given_or_generator(inp.opt("noise"), attrs, "sampler_step")?;
        Ok(vec![(
            "x_prev".into(),
            sampler_step(x_t, x0, guided, coefs, noise)?,
        )])
    },
};

/// HCTDiff's sampling batch at the paper preset: B = 32 trajectories of
/// T = 30 frames of 70 + 778 values (the hand's pose and vertices).
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (b, d) = (32usize, 30 * 848);
    let n = b * d;
    let schedule = crate::diffusion::NoiseSchedule::cosine(1000)?;
    let table = schedule.q_table(ctx)?;
    let x0 = Tensor::full(ctx, 0.5, &[b, d]);
    let t: Vec<u32> = (0..b as u32).map(|i| (i * 31) % 1000).collect();
    let t = Tensor::from_u32(ctx, &t, &[b])?;
    let x_t = Tensor::full(ctx, 0.25, &[b, d]);
    let (cond, uncond) = (x0.clone(), Tensor::full(ctx, -0.5, &[b, d]));
    let coefs = schedule.ddpm_coefs(500);
    let bytes = |operands: usize| Some((operands * n * 4) as f64);
    let (mut o1, mut o2, mut o3) = (0u32, 0u32, 0u32);
    let ctx1 = ctx.clone();
    Ok(vec![
        BenchCase {
            name: "diffusion/normal".into(),
            shape: vec![b, d],
            flops: None,
            bytes: bytes(1),
            run: Box::new(move || {
                o1 = o1.wrapping_add(2 * n as u32);
                normal(&ctx1, &[b, d], 7, o1).map(|_| ())
            }),
        },
        BenchCase {
            name: "diffusion/q_sample".into(),
            shape: vec![b, d],
            flops: None,
            bytes: bytes(2),
            run: Box::new(move || {
                o2 = o2.wrapping_add(2 * n as u32);
                q_sample(
                    &x0,
                    &t,
                    &table,
                    Noise::Generator {
                        seed: 7,
                        offset: o2,
                    },
                )
                .map(|_| ())
            }),
        },
        BenchCase {
            name: "diffusion/sampler_step_guided".into(),
            shape: vec![b, d],
            flops: None,
            bytes: bytes(4),
            run: Box::new(move || {
                o3 = o3.wrapping_add(2 * n as u32);
                sampler_step(
                    &x_t,
                    &cond,
                    Some((&uncond, 2.5)),
                    coefs,
                    Noise::Generator {
                        seed: 7,
                        offset: o3,
                    },
                )
                .map(|_| ())
            }),
        },
    ])
}
