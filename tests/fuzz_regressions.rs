//! The fuzz targets' regression corpus (`fuzz/regressions/<target>/`) run as
//! an ordinary test: every kept input (seeds, hand-made bad files and any
//! input a fuzz run found) goes through the same code as the cargo-fuzz
//! target (`latentact::fuzzing`) and must return without a panic. No
//! device needed.

use std::path::Path;

#[test]
fn regression_corpus_runs_without_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    let mut total = 0;
    for (name, target) in latentact::fuzzing::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{}: no regression inputs", dir.display());
        for f in &files {
            let data = std::fs::read(f).unwrap();
            let r = std::panic::catch_unwind(|| target(&data));
            assert!(r.is_ok(), "{name}: {} panicked", f.display());
        }
        eprintln!("{name}: {} inputs", files.len());
        total += files.len();
    }
    assert!(total >= 15, "{total} inputs");
}

/// The checkpoint seed of tools/fuzz_seeds.py carries a content hash that
/// the Rust code accepts (so the fuzzer starts past the hash check), and
/// flipping one byte of it is refused.
#[test]
fn checkpoint_seed_hash_matches_and_a_flipped_byte_is_caught() {
    let f = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/regressions/checkpoint/seed-params-and-moments");
    let mut data = std::fs::read(&f).unwrap();
    let stored = latentact::checkpoint::parse(&data, &f).unwrap();
    assert_eq!(stored.moment_names(), vec!["w"]);
    let n = data.len();
    data[n - 3] ^= 0x10;
    let err = format!(
        "{:#}",
        latentact::checkpoint::parse(&data, &f).err().unwrap()
    );
    assert!(err.contains("content hash"), "{err}");
}
