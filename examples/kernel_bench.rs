//! Times one kernel of the user's choosing, at the user's sizes, through the
//! public op API: warm-up runs (pipeline compilation), then N timed
//! repetitions, each followed by a sync so it measures the finished GPU work.
//! Prints the median milliseconds with GFLOP/s and the GB/s of the tensors
//! read and written.
//!
//! cargo run --release --example kernel_bench -- matmul 256 256 256
//! cargo run --release --example kernel_bench -- attention 32 128 64 --reps 50
//! cargo run --release --example kernel_bench -- softmax 4096 512
//! cargo run --release --example kernel_bench -- add 1048576
//! (`tests/kernel_bench_example.rs` runs it in `cargo test`.)

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use latentact::bench::BenchCase;
use latentact::ops::attention::attention;
use latentact::ops::elementwise::{binary, unary, Binary, Unary};
use latentact::ops::matmul::{matmul_with, MatmulOpts, Variant};
use latentact::ops::softmax::{log_softmax, softmax};
use latentact::runtime::KernelVariant;
use latentact::{Context, Tensor};

const USAGE: &str = "\
usage: kernel_bench OP DIMS... [--reps N] [--warmup N] [--variant V]
  matmul M K N          [M,K] @ [K,N]   (--variant naive|tiled|register|subgroup|blocked)
  attention BH T D      softmax(QK^T/sqrt(D)) V over BH slices of [T,D]
  softmax R C           row softmax of [R,C]  (also log_softmax)
  UNARY N               neg exp log sqrt rsqrt abs relu sigmoid tanh gelu silu square recip
  BINARY N              add sub mul div max min pow gt, on two [N] tensors
  --reps N              timed repetitions, 1..=100000 (default 20)
  --warmup N            untimed runs first, 0..=1000 (default 3)";

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Largest tensor the example builds on the host (1 GiB of f32).
const MAX_ELEMENTS: usize = 1 << 28;

#[allow(dead_code)] // the test includes this file and calls its functions itself
fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        println!("{USAGE}");
        return ExitCode::SUCCESS;
    }
    let spec = match parse(&args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("kernel_bench: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match Context::shared()
        .map_err(|e| e.to_string())
        .and_then(|ctx| run(&ctx, &spec).map_err(|e| e.to_string()))
    {
        Ok(t) => {
            println!("{}", t.line());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("kernel_bench: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Which op, at which sizes.
#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Matmul {
        m: usize,
        k: usize,
        n: usize,
        variant: Option<Variant>,
    },
    Attention {
        bh: usize,
        t: usize,
        d: usize,
    },
    Softmax {
        rows: usize,
        cols: usize,
        log: bool,
    },
    Unary {
        op: Unary,
        name: String,
        n: usize,
    },
    Binary {
        op: Binary,
        name: String,
        n: usize,
    },
}

/// A parsed command line.
#[derive(Clone, Debug, PartialEq)]
pub struct Spec {
    pub op: Op,
    pub reps: usize,
    pub warmup: usize,
}

/// Parses `OP DIMS... [--reps N] [--warmup N] [--variant V]`.
pub fn parse(args: &[String]) -> Result<Spec, String> {
    let (mut reps, mut warmup, mut variant) = (20, 3, None);
    let mut pos = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{flag} needs a value"))
        };
        match a.as_str() {
            "--reps" => reps = count(&value("--reps")?, "--reps", 1, 100_000)?,
            "--warmup" => warmup = count(&value("--warmup")?, "--warmup", 0, 1000)?,
            "--variant" => {
                let v = value("--variant")?;
                let names: Vec<_> = Variant::all().iter().map(|v| v.name()).collect();
                variant = Some(Variant::parse(&v).ok_or_else(|| {
                    format!("unknown matmul variant {v:?} (one of {})", names.join(", "))
                })?);
            }
            f if f.starts_with("--") => return Err(format!("unknown option {f}")),
            _ => pos.push(a.as_str()),
        }
    }
    let Some((&name, dims)) = pos.split_first() else {
        return Err("no op given".into());
    };
    let want = |names: &[&str]| -> Result<Vec<usize>, String> {
        if dims.len() != names.len() {
            return Err(format!(
                "{name} takes {} sizes ({}), got {}",
                names.len(),
                names.join(" "),
                dims.len()
            ));
        }
        let v = dims
            .iter()
            .zip(names)
            .map(|(d, n)| count(d, n, 1, MAX_ELEMENTS))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(v)
    };
    let op = match name {
        "matmul" => {
            let d = want(&["M", "K", "N"])?;
            check_size(name, &[&[d[0], d[1]], &[d[1], d[2]], &[d[0], d[2]]])?;
            Op::Matmul {
                m: d[0],
                k: d[1],
                n: d[2],
                variant,
            }
        }
        "attention" => {
            let d = want(&["BH", "T", "D"])?;
            check_size(name, &[&d])?;
            Op::Attention {
                bh: d[0],
                t: d[1],
                d: d[2],
            }
        }
        "softmax" | "log_softmax" => {
            let d = want(&["R", "C"])?;
            check_size(name, &[&d])?;
            Op::Softmax {
                rows: d[0],
                cols: d[1],
                log: name == "log_softmax",
            }
        }
        _ => {
            // Binary first: "gt" is both, and as a unary it needs a threshold.
            if let Some(op) = Binary::parse(name) {
                let n = want(&["N"])?[0];
                Op::Binary {
                    op,
                    name: name.into(),
                    n,
                }
            } else if let Some(op) = Unary::parse(name) {
                let n = want(&["N"])?[0];
                Op::Unary {
                    op,
                    name: name.into(),
                    n,
                }
            } else {
                return Err(format!("unknown op {name:?}"));
            }
        }
    };
    if variant.is_some() && !matches!(op, Op::Matmul { .. }) {
        return Err("--variant applies to matmul only".into());
    }
    Ok(Spec { op, reps, warmup })
}

fn count(s: &str, what: &str, lo: usize, hi: usize) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (lo..=hi).contains(&n) => Ok(n),
        _ => Err(format!(
            "{what} must be a whole number from {lo} to {hi}, not {s:?}"
        )),
    }
}

/// Every tensor of the op must fit the host-side limit.
fn check_size(name: &str, shapes: &[&[usize]]) -> Result<(), String> {
    for s in shapes {
        let n = s.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
        if n.is_none_or(|n| n > MAX_ELEMENTS) {
            return Err(format!(
                "{name}: a tensor of shape {s:?} exceeds {MAX_ELEMENTS} elements"
            ));
        }
    }
    Ok(())
}

/// One timing.
#[derive(Clone, Debug)]
pub struct Timing {
    pub name: String,
    pub shape: Vec<usize>,
    pub reps: usize,
    pub median_ms: f64,
    pub min_ms: f64,
    pub gflops: Option<f64>,
    pub gbps: f64,
    pub adapter: String,
}

impl Timing {
    pub fn line(&self) -> String {
        let flops = self
            .gflops
            .map(|g| format!("  {g:.2} GFLOP/s"))
            .unwrap_or_default();
        format!(
            "{} {:?}: median {:.4} ms (min {:.4}) over {} reps{flops}  {:.2} GB/s  [{}]",
            self.name, self.shape, self.median_ms, self.min_ms, self.reps, self.gbps, self.adapter
        )
    }
}

/// Deterministic inputs in [-1, 1): sizes, not values, decide the time.
fn input(ctx: &Arc<Context>, shape: &[usize], salt: usize) -> latentact::Result<Tensor> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 7919 + salt * 104_729) % 2003) as f32 / 1001.5 - 1.0)
        .collect();
    Tensor::from_slice(ctx, &data, shape)
}

/// The op as a `BenchCase` (the type `latentact bench` times), with its
/// floating-point operations and the bytes its tensors read and write.
fn case(ctx: &Arc<Context>, op: &Op) -> AnyResult<(BenchCase, f64)> {
    let f32s = |n: usize| (4 * n) as f64;
    Ok(match *op {
        Op::Matmul { m, k, n, variant } => {
            let variant = variant.unwrap_or_else(|| Variant::auto(ctx));
            if !variant.is_supported(ctx) {
                return Err(format!(
                    "matmul variant {} needs subgroups of at least 8 lanes, which {} lacks",
                    variant.name(),
                    ctx.adapter_name()
                )
                .into());
            }
            let (a, b) = (input(ctx, &[m, k], 1)?, input(ctx, &[k, n], 2)?);
            let c = BenchCase {
                name: format!("matmul/{}", variant.name()),
                shape: vec![m, k, n],
                flops: Some(2.0 * (m * k * n) as f64),
                bytes: None,
                run: Box::new(move || {
                    matmul_with(&a, &b, &MatmulOpts::default(), variant).map(|_| ())
                }),
            };
            (c, f32s(m * k + k * n + m * n))
        }
        Op::Attention { bh, t, d } => {
            let q = input(ctx, &[bh, t, d], 1)?;
            let k = input(ctx, &[bh, t, d], 2)?;
            let v = input(ctx, &[bh, t, d], 3)?;
            let c = BenchCase {
                name: "attention".into(),
                shape: vec![bh, t, d],
                // QK^T and PV, two multiply-adds each.
                flops: Some(4.0 * (bh * t * t * d) as f64),
                bytes: None,
                run: Box::new(move || attention(&q, &k, &v, None, None).map(|_| ())),
            };
            // Q, K, V in, O and the row log-sum-exp out.
            (c, f32s(4 * bh * t * d + bh * t))
        }
        Op::Softmax { rows, cols, log } => {
            let x = input(ctx, &[rows, cols], 1)?;
            let c = BenchCase {
                name: if log { "log_softmax" } else { "softmax" }.into(),
                shape: vec![rows, cols],
                // As the library's softmax bench: max, exp, sum, exp, mul.
                flops: Some(5.0 * (rows * cols) as f64),
                bytes: None,
                run: Box::new(move || if log { log_softmax(&x) } else { softmax(&x) }.map(|_| ())),
            };
            (c, f32s(2 * rows * cols))
        }
        Op::Unary { op, ref name, n } => {
            // Positive inputs keep log, sqrt and rsqrt finite.
            let x = Tensor::from_slice(ctx, &vec![1.5; n], &[n])?;
            let c = BenchCase {
                name: name.clone(),
                shape: vec![n],
                flops: None,
                bytes: None,
                run: Box::new(move || unary(&x, op).map(|_| ())),
            };
            (c, f32s(2 * n))
        }
        Op::Binary { op, ref name, n } => {
            let (a, b) = (input(ctx, &[n], 1)?, input(ctx, &[n], 2)?);
            let c = BenchCase {
                name: name.clone(),
                shape: vec![n],
                flops: Some(n as f64),
                bytes: None,
                run: Box::new(move || binary(&a, &b, op).map(|_| ())),
            };
            (c, f32s(3 * n))
        }
    })
}

/// Warm-up runs, then `spec.reps` timed runs, each synced.
pub fn run(ctx: &Arc<Context>, spec: &Spec) -> AnyResult<Timing> {
    let (mut case, bytes) = case(ctx, &spec.op)?;
    for _ in 0..spec.warmup {
        (case.run)()?;
    }
    ctx.sync()?;
    let mut samples = Vec::with_capacity(spec.reps);
    for _ in 0..spec.reps {
        let t = Instant::now();
        (case.run)()?;
        ctx.sync()?;
        samples.push(t.elapsed().as_secs_f64());
    }
    samples.sort_by(f64::total_cmp);
    let median = samples[samples.len() / 2];
    Ok(Timing {
        name: case.name,
        shape: case.shape,
        reps: spec.reps,
        median_ms: median * 1e3,
        min_ms: samples[0] * 1e3,
        gflops: case.flops.map(|f| f / median / 1e9),
        gbps: bytes / median / 1e9,
        adapter: ctx.adapter_name(),
    })
}
