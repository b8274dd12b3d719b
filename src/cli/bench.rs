//! `latentact bench`: the same cases as the criterion benches, for scripts.

use clap::Args;

use crate::bench::{all_cases, time_case};
use crate::runtime::Context;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// One JSON object per line: {"name", "shape", "ms", "gflops", "adapter"}.
    #[arg(long)]
    json: bool,
    /// Only cases whose name contains this substring.
    #[arg(long)]
    filter: Option<String>,
    /// Seconds of timing per case (after a warm-up run), a finite number in (0, 1e7].
    #[arg(long, default_value_t = 1.0, value_parser = super::limits::seconds)]
    seconds: f64,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let ctx = Context::new()?;
    if !args.json {
        println!("adapter: {}", ctx.adapter_name());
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
        let r = time_case(&ctx, case, args.seconds)?;
        let profile = ctx.take_profile();
        if !profile.is_empty() {
            let total: f64 = profile.iter().map(|r| r.2).sum();
            eprintln!(
                "{} {:?}: time by kernel (LATENTACT_PROFILE=1, each dispatch run alone)",
                case.name, case.shape
            );
            for (key, n, secs) in profile.iter().take(12) {
                eprintln!(
                    "  {:5.1}%  {:>9.3} ms  {:>6} x  {key}",
                    100.0 * secs / total,
                    secs * 1e3,
                    n
                );
            }
        }
        if args.json {
            println!("{}", serde_json::to_string(&r)?);
        } else {
            let gf = r
                .gflops
                .map(|g| format!("{g:8.2} GFLOP/s"))
                .unwrap_or_default();
            println!(
                "{:<28} {:<22} {:10.3} ms {}",
                r.name,
                format!("{:?}", r.shape),
                r.ms,
                gf
            );
        }
    }
    Ok(())
}
