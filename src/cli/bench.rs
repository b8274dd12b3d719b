//! `latentact bench`: the same cases as the criterion benches, for scripts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;

use crate::bench::{all_cases, revision, time_case, variant_text, BenchResult};
use crate::runtime::profiler::by_family;
use crate::runtime::{Context, ContextOptions, ProfileMode, ProfileRow, VariantOverrides};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// One JSON object per line: name, shape, ms (median), p10_ms, p90_ms,
    /// samples, gflops, gbps, adapter, revision, variant (the kernel variants
    /// the case ran, per family) and baseline_ms, ratio with --baseline.
    #[arg(long)]
    json: bool,
    /// Only cases whose name contains this substring.
    #[arg(long)]
    filter: Option<String>,
    /// Seconds of timing per case (after a warm-up run), a finite number in (0, 1e7].
    #[arg(long, default_value_t = 1.0, value_parser = super::limits::seconds)]
    seconds: f64,
    /// An earlier `bench --json` output: print each case's median against that
    /// run's (ratio = now / then, so above 1 is slower). Compare only runs of
    /// one sitting on one machine.
    #[arg(long, value_name = "FILE.jsonl")]
    baseline: Option<PathBuf>,
    /// Force kernel variants, as LATENTACT_VARIANT does (which it replaces):
    /// `matmul=tiled,softmax=rows`. Cases that run every variant of a family
    /// then run the forced one only; an unknown name, or a variant this
    /// adapter cannot run, is an error naming the known ones.
    #[arg(long, value_name = "FAMILY=VARIANT,...")]
    variant: Option<String>,
    /// Time each case by kernel family as well (as LATENTACT_PROFILE=1): GPU
    /// timestamps around every dispatch of the normal run where the adapter
    /// has them, else each dispatch run alone. Printed after each case (with
    /// --json: `profile` and `profile_kernels` fields, ms and dispatches per
    /// run by family and by kernel).
    #[arg(long)]
    profile: bool,
}

/// Medians (ms) of an earlier run by (name, shape).
type Baseline = BTreeMap<(String, Vec<usize>), f64>;

fn read_baseline(path: &Path) -> anyhow::Result<Baseline> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the baseline {}", path.display()))?;
    let mut out = Baseline::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || !line.trim_start().starts_with('{') {
            continue; // `bench` without --json prints other lines too
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{} line {}: not JSON", path.display(), i + 1))?;
        let name = v["name"].as_str();
        let shape: Option<Vec<usize>> = v["shape"]
            .as_array()
            .and_then(|a| a.iter().map(|d| d.as_u64().map(|d| d as usize)).collect());
        let ms = v["ms"].as_f64();
        match (name, shape, ms) {
            (Some(n), Some(s), Some(ms)) => {
                out.insert((n.to_string(), s), ms);
            }
            _ => anyhow::bail!(
                "{} line {}: expected a bench --json record with name, shape and ms",
                path.display(),
                i + 1
            ),
        }
    }
    if out.is_empty() {
        anyhow::bail!("{}: no bench --json records", path.display());
    }
    Ok(out)
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let baseline = args.baseline.as_deref().map(read_baseline).transpose()?;
    let mut options = ContextOptions::from_env()?;
    if let Some(spec) = &args.variant {
        options.variants =
            VariantOverrides::parse(spec).with_context(|| format!("--variant {spec}"))?;
    }
    if args.profile {
        options.profile = ProfileMode::Timestamps;
    }
    let ctx = Context::with_options(options)?;
    let rev = revision();
    if !args.json {
        let forced = ctx.variant_overrides();
        let forced = if forced.is_empty() {
            String::new()
        } else {
            format!(", variants forced: {forced}")
        };
        println!("adapter: {}, revision {rev}{forced}", ctx.adapter_name());
    }
    let mut cases = all_cases(&ctx)?;
    cases.retain(|c| {
        args.filter
            .as_ref()
            .is_none_or(|f| c.name.contains(f.as_str()))
    });
    if cases.is_empty() {
        anyhow::bail!("no bench case matches {:?}", args.filter);
    }
    for case in &mut cases {
        let r = time_case(&ctx, case, args.seconds, &rev)?;
        let profile = ctx.take_profile()?;
        let then = baseline
            .as_ref()
            .and_then(|b| b.get(&(r.name.clone(), r.shape.clone())).copied());
        if args.json {
            let mut v = serde_json::to_value(&r)?;
            if !profile.is_empty() {
                v["profile_mode"] = ctx.profile_mode().describe().into();
                v["profile"] = profile_json(&by_family(&profile), r.runs);
                v["profile_kernels"] = profile_json(&profile, r.runs);
            }
            if let Some(then) = then {
                v["baseline_ms"] = then.into();
                v["ratio"] = (r.ms / then).into();
            }
            println!("{v}");
        } else {
            println!("{}", text_line(&r, then));
            print_profile(&ctx, &profile, &r);
        }
    }
    Ok(())
}

/// Milliseconds and dispatches per run of each row (a kernel or a family).
fn profile_json(rows: &[ProfileRow], runs: usize) -> serde_json::Value {
    let per_run = |x: f64| x / runs.max(1) as f64;
    rows.iter()
        .map(|f| {
            serde_json::json!({
                "name": f.kernel,
                "ms": per_run(f.seconds * 1e3),
                "dispatches": per_run(f.dispatches as f64),
            })
        })
        .collect()
}

/// name, shape, median [p10, p90] ms, throughput, the variants, and the ratio
/// to the baseline.
fn text_line(r: &BenchResult, then: Option<f64>) -> String {
    let mut line = format!(
        "{:<28} {:<22} {:10.3} ms [{:.3}, {:.3}] n={:<3}",
        r.name,
        format!("{:?}", r.shape),
        r.ms,
        r.p10_ms,
        r.p90_ms,
        r.samples
    );
    if let Some(g) = r.gflops {
        line += &format!(" {g:8.2} GFLOP/s");
    }
    if let Some(g) = r.gbps {
        line += &format!(" {g:7.2} GB/s");
    }
    line += &format!("  {}", variant_text(&r.variant));
    if let Some(then) = then {
        line += &format!("  x{:.3} vs baseline {then:.3} ms", r.ms / then);
    }
    line
}

/// The case's time per run by kernel family and its most expensive kernels
/// (`--profile`, LATENTACT_PROFILE), beside its wall time per run.
fn print_profile(ctx: &Context, rows: &[ProfileRow], r: &BenchResult) {
    if rows.is_empty() {
        return;
    }
    let runs = r.runs.max(1) as f64;
    let total: f64 = rows.iter().map(|r| r.seconds).sum::<f64>() / runs;
    println!(
        "  profile ({}): {:.3} ms of device time per run of {:.3} ms wall",
        ctx.profile_mode().describe(),
        total * 1e3,
        r.ms
    );
    let line = |row: &ProfileRow, name: &str| {
        let secs = row.seconds / runs;
        println!(
            "    {:5.1}%  {:>9.3} ms  {:>7.1} dispatches  {name}",
            100.0 * secs / total,
            secs * 1e3,
            row.dispatches as f64 / runs,
        );
    };
    println!("   by family:");
    for f in &by_family(rows) {
        line(f, &f.kernel);
    }
    println!("   top kernels:");
    for k in rows.iter().take(12) {
        line(k, &k.kernel);
    }
}
