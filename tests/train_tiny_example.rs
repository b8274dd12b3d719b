//! Runs `examples/train_tiny.rs` (InterCode trained through the library API,
//! checkpointed and reloaded) as a test. Included as a module rather than
//! spawned, because `cargo test --test train_tiny_example` does not build
//! the example binary.

#[path = "../examples/train_tiny.rs"]
mod train_tiny;

#[test]
fn train_tiny_example_learns_and_round_trips_its_checkpoint() {
    // 24 steps rather than the example's 40 keep the test near 7 s on
    // lavapipe (about 3 s of synthesis, 0.15 s a step); the loss falls by a
    // third by then (measured 1.11 -> 0.72).
    match train_tiny::run(24) {
        Ok(r) => {
            eprintln!("{r:?}");
            assert!(r.last < r.first && r.eval.is_finite(), "{r:?}");
        }
        Err(e) => panic!("examples/train_tiny.rs: {e}"),
    }
}

#[test]
fn train_tiny_example_rejects_bad_step_counts() {
    let args = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert_eq!(train_tiny::parse_steps(&args(&[])), Ok(40));
    assert_eq!(train_tiny::parse_steps(&args(&["12"])), Ok(12));
    for bad in [&["3"][..], &["x"], &["10", "20"]] {
        let e = train_tiny::parse_steps(&args(bad)).unwrap_err();
        assert!(
            e.contains("STEPS") || e.contains("argument"),
            "{bad:?}: {e}"
        );
    }
}
