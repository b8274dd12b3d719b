//! Benchmark cases shared by `latentact bench` and the criterion benches, so
//! both measure exactly the same work. A case records its op(s) into the
//! encoder when `run` is called; the timer submits and waits after a batch.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::runtime::{Context, Result, VariantsRan};

pub mod training;

pub use crate::ops::BenchCase;

/// One case's timing: the median over `samples` batches, with the 10th and
/// 90th percentiles as its spread.
#[derive(Serialize, Debug, Clone)]
pub struct BenchResult {
    pub name: String,
    pub shape: Vec<usize>,
    /// Median time of one run.
    pub ms: f64,
    pub p10_ms: f64,
    pub p90_ms: f64,
    /// Timed batches (each of one or more runs, ending in a sync).
    pub samples: usize,
    /// Runs timed, over all batches (a profile covers these runs).
    pub runs: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflops: Option<f64>,
    /// Memory throughput at the median, for cases that state their bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gbps: Option<f64>,
    pub adapter: String,
    /// The code measured: `git describe --always --dirty` of the source tree.
    pub revision: String,
    /// The kernel variants the case ran, per family (`{"matmul": ["tiled"]}`;
    /// empty for ops with one kernel only).
    pub variant: VariantsRan,
}

/// `git describe --always --dirty` of the tree this binary was built from
/// (recorded by build.rs), or `unknown` when it was built outside a checkout.
pub fn revision() -> String {
    env!("LATENTACT_REVISION").to_string()
}

/// All cases: every op family's (the op table), then the metrics, the
/// synthetic world, the training loops and the models.
pub fn all_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    cases.extend(crate::op_table::bench_cases(ctx)?);
    cases.extend(crate::metrics::bench_cases(ctx)?);
    cases.extend(crate::synth::bench_cases(ctx)?);
    cases.extend(training::cases(ctx)?);
    cases.extend(crate::model::bench::bench_cases(ctx)?);
    Ok(cases)
}

/// Times one case: a warm-up run (pipeline compile), then batches of runs
/// until `budget_s` seconds have passed (at least 3, at most 50 batches),
/// reporting the median, 10th and 90th percentile batch time per run. Each
/// batch ends with a sync, so the figure includes submit overhead amortised
/// over the batch. `revision` goes into the result as it is, and the
/// variants the warm-up run chose as its `variant`.
pub fn time_case(
    ctx: &Context,
    case: &mut BenchCase,
    budget_s: f64,
    revision: &str,
) -> Result<BenchResult> {
    let (warm, variant) = ctx.record_variants(|| (case.run)());
    warm?;
    ctx.sync()?;
    // A profile covers the timed runs only, not the warm-up's compiles.
    ctx.take_profile()?;
    // Size a batch to take ~1/10 of the budget, at least one run.
    let t0 = Instant::now();
    (case.run)()?;
    ctx.sync()?;
    let one = t0.elapsed().as_secs_f64().max(1e-6);
    let per_batch = ((budget_s / 10.0) / one).clamp(1.0, 1000.0) as usize;
    let mut samples = Vec::new();
    let start = Instant::now();
    while samples.len() < 3 || (start.elapsed().as_secs_f64() < budget_s && samples.len() < 50) {
        let t = Instant::now();
        for _ in 0..per_batch {
            (case.run)()?;
        }
        ctx.sync()?;
        samples.push(t.elapsed().as_secs_f64() / per_batch as f64);
    }
    samples.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    let secs = at(0.5);
    Ok(BenchResult {
        name: case.name.clone(),
        shape: case.shape.clone(),
        ms: secs * 1e3,
        p10_ms: at(0.1) * 1e3,
        p90_ms: at(0.9) * 1e3,
        samples: samples.len(),
        runs: 1 + per_batch * samples.len(),
        gflops: case.flops.map(|f| f / secs / 1e9),
        gbps: case.bytes.map(|b| b / secs / 1e9),
        adapter: ctx.adapter_name(),
        revision: revision.to_string(),
        variant,
    })
}

/// `matmul=tiled softmax=lanes+rows`: the variants of a bench line, in the
/// override's syntax (one family per word), or `-` when none chose.
pub fn variant_text(ran: &VariantsRan) -> String {
    if ran.is_empty() {
        return "-".into();
    }
    let words: Vec<String> = ran
        .iter()
        .map(|(family, names)| format!("{family}={}", names.join("+")))
        .collect();
    words.join(" ")
}
