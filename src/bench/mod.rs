//! Benchmark cases shared by `latentact bench` and the criterion benches, so
//! both measure exactly the same work. A case records its op(s) into the
//! encoder when `run` is called; the timer submits and waits after a batch.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::runtime::{Context, Result};

pub mod training;

pub use crate::ops::BenchCase;

#[derive(Serialize, Debug, Clone)]
pub struct BenchResult {
    pub name: String,
    pub shape: Vec<usize>,
    pub ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflops: Option<f64>,
    pub adapter: String,
}

/// All cases of every op family.
pub fn all_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    cases.extend(crate::ops::elementwise::bench_cases(ctx)?);
    cases.extend(crate::ops::reduce::bench_cases(ctx)?);
    cases.extend(crate::ops::softmax::bench_cases(ctx)?);
    cases.extend(crate::ops::layernorm::bench_cases(ctx)?);
    cases.extend(crate::ops::matmul::bench_cases(ctx)?);
    cases.extend(crate::ops::attention::bench_cases(ctx)?);
    cases.extend(crate::ops::conv3d::bench_cases(ctx)?);
    cases.extend(crate::ops::maxpool3d::bench_cases(ctx)?);
    cases.extend(crate::ops::vq::bench_cases(ctx)?);
    cases.extend(crate::ops::gumbel::bench_cases(ctx)?);
    cases.extend(crate::ops::lbs::bench_cases(ctx)?);
    cases.extend(crate::ops::shape::bench_cases(ctx)?);
    cases.extend(crate::ops::loss::bench_cases(ctx)?);
    cases.extend(crate::metrics::bench_cases(ctx)?);
    cases.extend(crate::synth::bench_cases(ctx)?);
    cases.extend(training::cases(ctx)?);
    cases.extend(crate::model::bench::bench_cases(ctx)?);
    Ok(cases)
}

/// Times one case: a warm-up run (pipeline compile), then batches of runs
/// until `budget_s` seconds have passed, reporting the median batch time per
/// run. Each batch ends with a sync, so the figure includes submit overhead
/// amortised over the batch.
pub fn time_case(ctx: &Context, case: &mut BenchCase, budget_s: f64) -> Result<BenchResult> {
    (case.run)()?;
    ctx.sync()?;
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
    let secs = samples[samples.len() / 2];
    Ok(BenchResult {
        name: case.name.clone(),
        shape: case.shape.clone(),
        ms: secs * 1e3,
        gflops: case.flops.map(|f| f / secs / 1e9),
        adapter: ctx.adapter_name(),
    })
}
