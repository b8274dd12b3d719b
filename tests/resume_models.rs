//! `train --resume` on the five real models at the tiny preset, through the
//! binary: a run stopped mid-epoch or at an epoch boundary and resumed ends
//! with the same final checkpoint, bit for bit (every parameter, frozen
//! buffer and optimiser moment, the step and the RNG state), as a straight
//! run. The ignored test SIGKILLs runs at random moments and checks that
//! `best`/`last` always load and that the run resumes to the same result.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use latentact::checkpoint;
use latentact::data::{Dataset, SplitKind};

const BATCH: usize = 8;
const EPOCHS: u64 = 3;

fn latentact() -> Command {
    // LATENTACT_TEST_BIN runs these tests against another build (an older
    // one, to see them fail).
    let bin = std::env::var_os("LATENTACT_TEST_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_latentact")));
    let mut c = Command::new(bin);
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    c
}

fn root() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(out: Output, what: &str) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{stderr}",
        out.status
    );
    stderr
}

/// 24 clips of 8 frames in shards of 8.
fn dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let ds = root().join("ds");
        let out = latentact()
            .args([
                "data",
                "synth",
                "--clips",
                "24",
                "--frames",
                "8",
                "--shard-size",
                "8",
            ])
            .arg("--out")
            .arg(&ds)
            .output()
            .unwrap();
        ok(out, "data synth");
        ds
    })
}

/// Batches per epoch of the task split's train part.
fn per_epoch() -> u64 {
    let data = Dataset::open(dataset()).unwrap();
    data.split(SplitKind::Task)
        .unwrap()
        .train
        .len()
        .div_ceil(BATCH) as u64
}

fn train(model: &str, out: &Path, extra: &[&str]) -> Command {
    let mut c = latentact();
    c.args([
        "train",
        model,
        "--preset",
        "tiny",
        "--batch-size",
        "8",
        "--seed",
        "5",
    ])
    .arg("--data")
    .arg(dataset())
    .arg("--out")
    .arg(out)
    .args(extra);
    if matches!(model, "indexer" | "interpred" | "latentact-diff") {
        c.arg("--intercode").arg(intercode());
    }
    c
}

/// The straight intercode run (its best checkpoint is the dependency of
/// the indexer and interpred runs).
fn intercode_straight() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = root().join("intercode-straight");
        let e = EPOCHS.to_string();
        let mut c = latentact();
        c.args([
            "train",
            "intercode",
            "--preset",
            "tiny",
            "--batch-size",
            "8",
            "--seed",
            "5",
        ])
        .arg("--data")
        .arg(dataset())
        .arg("--out")
        .arg(&dir)
        .args(["--epochs", &e]);
        ok(c.output().unwrap(), "straight intercode run");
        dir
    })
}

fn intercode() -> PathBuf {
    intercode_straight().join("best.safetensors")
}

/// Every tensor's dtype, shape and bytes, and the metadata that a resume
/// must reproduce (step, RNG, optimiser step, epoch position).
type Tensors = Vec<(String, String, Vec<usize>, Vec<u8>)>;

fn state(path: &Path) -> (Tensors, Vec<(String, String)>) {
    let (stored, _) = checkpoint::read(path).unwrap();
    let tensors = stored
        .tensors
        .into_iter()
        .map(|(n, t)| (n, format!("{:?}", t.dtype), t.shape, t.bytes))
        .collect();
    let keys = [
        "step",
        "rng_seed",
        "rng_offset",
        "optimizer_step",
        "extra.epoch",
        "extra.batch_in_epoch",
        "extra.model",
    ];
    let meta = keys
        .iter()
        .map(|k| {
            (
                k.to_string(),
                stored.meta.get(*k).cloned().unwrap_or_default(),
            )
        })
        .collect();
    (tensors, meta)
}

fn assert_same(model: &str, what: &str, a: &Path, b: &Path) {
    let (ta, ma) = state(a);
    let (tb, mb) = state(b);
    assert_eq!(ma, mb, "{model} {what}: metadata differs");
    assert_eq!(
        ta.iter().map(|t| &t.0).collect::<Vec<_>>(),
        tb.iter().map(|t| &t.0).collect::<Vec<_>>(),
        "{model} {what}: tensor names differ"
    );
    let moments = ta.iter().filter(|t| t.0.starts_with("optimizer.")).count();
    assert!(
        moments > 0,
        "{model}: no optimiser moments in {}",
        a.display()
    );
    for (x, y) in ta.iter().zip(&tb) {
        assert!(x == y, "{model} {what}: tensor {} differs", x.0);
    }
    eprintln!(
        "{model} {what}: {} tensors ({moments} moments) bit-identical",
        ta.len()
    );
}

fn resume_case(model: &str) {
    let n = per_epoch();
    assert!(n >= 2, "need at least 2 batches per epoch, have {n}");
    let e = EPOCHS.to_string();
    let straight = if model == "intercode" {
        intercode_straight().to_path_buf()
    } else {
        let dir = root().join(format!("{model}-straight"));
        ok(
            train(model, &dir, &["--epochs", &e]).output().unwrap(),
            "straight run",
        );
        dir
    };
    for (what, first_steps) in [("mid-epoch", n + 1), ("epoch boundary", n)] {
        let dir = root().join(format!("{model}-{}", what.replace(' ', "-")));
        let s = first_steps.to_string();
        ok(
            train(model, &dir, &["--epochs", &e, "--steps", &s])
                .output()
                .unwrap(),
            "first part",
        );
        let (_, info) = checkpoint::read(&dir.join("last.safetensors")).unwrap();
        assert_eq!(info.step, first_steps);
        ok(
            train(model, &dir, &["--epochs", &e, "--resume"])
                .output()
                .unwrap(),
            "resumed part",
        );
        assert_same(
            model,
            what,
            &straight.join("last.safetensors"),
            &dir.join("last.safetensors"),
        );
    }
}

#[test]
fn intercode_resumes_bit_identically() {
    resume_case("intercode");
}

#[test]
fn indexer_resumes_bit_identically() {
    resume_case("indexer");
}

#[test]
fn interpred_resumes_bit_identically() {
    resume_case("interpred");
}

#[test]
fn hctformer_resumes_bit_identically() {
    resume_case("hctformer");
}

#[test]
fn hctdiff_resumes_bit_identically() {
    resume_case("hctdiff");
}

#[test]
fn latentact_diff_resumes_bit_identically() {
    resume_case("latentact-diff");
}

/// A small xorshift generator seeded from the clock (the seed is printed).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// SIGKILLs an InterCode run (it has the most non-gradient state: the RVQ
/// codebooks, counts and flags) at random moments, at least 10 times, and
/// after each kill checks that `last` and `best` load (content hash
/// verified), that `last`'s best step is held by `best` (or `best` is one
/// save ahead), then finishes with `--resume` and compares with a straight
/// run. Prints the counts.
#[test]
#[ignore = "slow: many training runs (run with --ignored)"]
fn sigkill_at_random_moments_leaves_loadable_checkpoints() {
    let model = "intercode";
    let epochs = "12";
    let straight = root().join("kill-straight");
    let t0 = Instant::now();
    ok(
        train(model, &straight, &["--epochs", epochs])
            .output()
            .unwrap(),
        "straight run",
    );
    let full = t0.elapsed();
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
        | 1;
    eprintln!("straight run: {full:?}; kill seed {seed}");
    let mut rng = Rng(seed);
    let dir = root().join("kill-resumed");
    let (mut kills, mut finished, mut with_last, mut with_best, mut best_ahead) = (0, 0, 0, 0, 0);
    let mut attempts = 0;
    let mut tmp_left = 0;
    while kills < 12 {
        attempts += 1;
        assert!(attempts < 60, "the run keeps finishing before the kill");
        let mut child = train(model, &dir, &["--epochs", epochs, "--resume"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let wait = Duration::from_millis(rng.next() % (full.as_millis() as u64).max(1));
        std::thread::sleep(wait);
        match child.try_wait().unwrap() {
            Some(status) => {
                let out = child.wait_with_output().unwrap();
                assert!(
                    status.success(),
                    "run failed: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
                finished += 1;
                // Start over, so that later kills still land mid-run.
                std::fs::remove_dir_all(&dir).unwrap();
                continue;
            }
            None => {
                child.kill().unwrap(); // SIGKILL on unix
                child.wait().unwrap();
                kills += 1;
            }
        }
        if dir.exists() {
            tmp_left += std::fs::read_dir(&dir)
                .unwrap()
                .filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .contains(".tmp-")
                })
                .count();
        }
        let last = dir.join("last.safetensors");
        let best = dir.join("best.safetensors");
        let last_info = last.exists().then(|| {
            with_last += 1;
            checkpoint::read(&last)
                .unwrap_or_else(|e| panic!("kill {kills}: last does not load: {e:#}"))
                .1
        });
        let best_info = best.exists().then(|| {
            with_best += 1;
            checkpoint::read(&best)
                .unwrap_or_else(|e| panic!("kill {kills}: best does not load: {e:#}"))
                .1
        });
        if let Some(l) = &last_info {
            let b: u64 = l.extra["best_step"].parse().unwrap();
            let bi = best_info
                .as_ref()
                .expect("last names a best step: best must exist");
            assert!(
                bi.step == b || bi.step > l.step,
                "kill {kills}: last (step {}) names best step {b}, best holds step {}",
                l.step,
                bi.step
            );
            if bi.step != b {
                best_ahead += 1;
            }
        }
        eprintln!(
            "kill {kills} after {wait:?}: last at step {:?}, best at step {:?}",
            last_info.map(|i| i.step),
            best_info.map(|i| i.step)
        );
    }
    ok(
        train(model, &dir, &["--epochs", epochs, "--resume"])
            .output()
            .unwrap(),
        "final resume",
    );
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-") || n == ".latentact.lock")
        .collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
    assert_same(
        model,
        "after kills",
        &straight.join("last.safetensors"),
        &dir.join("last.safetensors"),
    );
    assert_same(
        model,
        "best after kills",
        &straight.join("best.safetensors"),
        &dir.join("best.safetensors"),
    );
    eprintln!(
        "SIGKILL: {kills} kills in {attempts} attempts ({finished} runs finished before the \
         kill); after the kills last existed {with_last} times, best {with_best} times, best one \
         save ahead of last {best_ahead} times, {tmp_left} half-written temporaries left (removed \
         by the next run); every checkpoint loaded and the final resume matched the straight run"
    );
}
