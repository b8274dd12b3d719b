//! Running the `latentact` binary from a test: the command, its combined
//! output, and success with the output shown on failure. Shared by the CLI
//! tests of the models (`cli_hctdiff`, `cli_latentact_diff`, `eval_samples`).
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
