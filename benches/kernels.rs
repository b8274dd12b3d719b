//! Criterion benchmarks of every kernel family: the same cases as
//! `latentact bench` (src/bench.rs), timed as batches ended by one sync.

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use latentact::bench::all_cases;
use latentact::Context;

fn kernels(c: &mut Criterion) {
    let ctx = Context::shared().expect("a Vulkan adapter (install mesa-vulkan-drivers)");
    eprintln!("adapter: {}", ctx.adapter_name());
    let mut group = c.benchmark_group("kernels");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for mut case in all_cases(&ctx).expect("bench cases") {
        if let Some(f) = case.flops {
            group.throughput(Throughput::Elements(f as u64));
        }
        let id = format!("{}/{:?}", case.name, case.shape);
        group.bench_function(id, |b| {
            b.iter_custom(|iters| {
                let t = Instant::now();
                for _ in 0..iters {
                    (case.run)().expect("bench run");
                }
                ctx.sync().expect("sync");
                t.elapsed()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
