//! The cost of one dispatch on this adapter, host and device together: a chain
//! of N element-wise adds over tiny tensors, submitted as a normal run would
//! submit them, then one sync. With tensors of 4 elements the kernel itself is
//! negligible, so the time per add is what every dispatch of a model step pays
//! on top of its arithmetic (uniform buffer, bind group, pass, barrier, the
//! driver's launch).
//!
//! cargo run --release --example dispatch_cost -- [N] [ELEMENTS]

use std::time::Instant;

use latentact::ops::elementwise::add;
use latentact::{Context, Tensor};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let n = args.first().copied().unwrap_or(2000);
    let len = args.get(1).copied().unwrap_or(4);
    let ctx = Context::new()?;
    let y = Tensor::from_slice(&ctx, &vec![1.0; len], &[len])?;
    let mut best = f64::INFINITY;
    for round in 0..6 {
        let mut x = Tensor::from_slice(&ctx, &vec![0.0; len], &[len])?;
        ctx.sync()?;
        let t = Instant::now();
        for _ in 0..n {
            x = add(&x, &y)?;
        }
        ctx.sync()?;
        let secs = t.elapsed().as_secs_f64();
        if round > 0 {
            best = best.min(secs);
        }
        let got = x.to_vec()?[0];
        if got != n as f32 {
            return Err(format!("chain of {n} adds gave {got}").into());
        }
    }
    println!(
        "{n} adds of {len} elements: best {:.3} ms, {:.1} us per dispatch",
        best * 1e3,
        best / n as f64 * 1e6
    );
    Ok(())
}
