//! Running the `latentact` binary from a test: the command, its combined
//! output, and success with the output shown on failure. Shared by the CLI
//! tests of the models (`cli_hctdiff`, `cli_latentact_diff`, `cli_official_options`,
//! `eval_samples`), and a small synthesised dataset for them.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// The binary, with a runtime dir for the Vulkan loader when none is set.
pub fn latentact() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_latentact"));
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    c
}

pub fn run(args: &[&str]) -> Output {
    latentact().args(args).output().unwrap()
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[track_caller]
pub fn succeeds(o: Output) -> String {
    let t = text(&o);
    assert!(o.status.success(), "failed ({}):\n{t}", o.status);
    t
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// An empty scratch folder `latentact-<name>-<pid>` under the temp dir.
pub fn fresh_root(name: &str) -> std::path::PathBuf {
    let root = std::env::temp_dir().join(format!("latentact-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

/// `data synth` of 24 clips of 8 frames (shards of 8) into `root/ds`.
pub fn synth_small(root: &Path) -> std::path::PathBuf {
    let ds = root.join("ds");
    succeeds(run(&[
        "data",
        "synth",
        "--clips",
        "24",
        "--frames",
        "8",
        "--shard-size",
        "8",
        "--out",
        p(&ds),
    ]));
    ds
}
