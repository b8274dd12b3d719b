//! Runs `examples/kernel_bench.rs` (one kernel timed through the public op
//! API) as a test, at small sizes, and checks its usage errors. Included as
//! a module rather than spawned, because `cargo test --test
//! kernel_bench_example` does not build the example binary.

mod common;

#[path = "../examples/kernel_bench.rs"]
mod kernel_bench;

use kernel_bench::{parse, run, Op};

fn args(s: &str) -> Vec<String> {
    s.split_whitespace().map(String::from).collect()
}

#[test]
fn kernel_bench_times_each_op_family() {
    let ctx = common::ctx();
    for line in [
        "matmul 64 32 48 --reps 3 --warmup 1",
        "matmul 64 32 48 --reps 3 --variant naive",
        "attention 4 30 16 --reps 3",
        "softmax 64 100 --reps 3",
        "log_softmax 64 100 --reps 3",
        "relu 4096 --reps 3",
        "add 4096 --reps 3",
    ] {
        let spec = parse(&args(line)).unwrap_or_else(|e| panic!("{line}: {e}"));
        let t = run(&ctx, &spec).unwrap_or_else(|e| panic!("{line}: {e}"));
        eprintln!("{}", t.line());
        assert_eq!(t.reps, 3, "{line}");
        assert!(
            t.median_ms > 0.0 && t.median_ms.is_finite(),
            "{line}: {t:?}"
        );
        assert!(t.min_ms <= t.median_ms, "{line}: {t:?}");
        assert!(t.gbps > 0.0, "{line}: {t:?}");
        // Unary ops report bandwidth only.
        assert_eq!(t.gflops.is_some(), !line.starts_with("relu"), "{line}");
    }
}

#[test]
fn kernel_bench_parses_and_rejects_arguments() {
    let s = parse(&args("matmul 256 128 64")).unwrap();
    assert!(matches!(
        s.op,
        Op::Matmul {
            m: 256,
            k: 128,
            n: 64,
            variant: None
        }
    ));
    assert_eq!((s.reps, s.warmup), (20, 3));
    // "gt" is the binary comparison; the unary one needs a threshold.
    assert!(matches!(
        parse(&args("gt 8")).unwrap().op,
        Op::Binary { .. }
    ));
    assert!(matches!(
        parse(&args("gt:0.5 8")).unwrap().op,
        Op::Unary { .. }
    ));
    for (line, want) in [
        ("", "no op given"),
        ("conv9d 4", "unknown op \"conv9d\""),
        ("matmul 4 4", "matmul takes 3 sizes (M K N), got 2"),
        ("matmul 4 0 4", "K must be a whole number from 1"),
        ("softmax 4 x", "C must be a whole number"),
        ("matmul 65536 65536 1", "exceeds"),
        ("add 8 --reps 0", "--reps must be a whole number from 1"),
        ("add 8 --reps", "--reps needs a value"),
        ("add 8 --variant naive", "--variant applies to matmul only"),
        (
            "matmul 8 8 8 --variant fast",
            "unknown matmul variant \"fast\"",
        ),
        ("add 8 --fast", "unknown option --fast"),
    ] {
        let e = parse(&args(line)).unwrap_err();
        assert!(e.contains(want), "{line:?}: {e:?} lacks {want:?}");
    }
}
