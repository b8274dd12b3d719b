//! `--help` of every pipeline command runs and documents its defaults.

use std::process::Command;

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(args)
        .arg("--help")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?} --help failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn every_command_has_help() {
    let top = help(&[]);
    for c in ["train", "eval", "predict", "render", "demo", "benchmark"] {
        assert!(top.contains(c), "{c} missing from the top-level help");
    }
    let t = help(&["train"]);
    assert!(t.contains("--resume") && t.contains("[default: small]") && t.contains("--intercode"));
    let e = help(&["eval"]);
    assert!(
        e.contains("[default: forecast,interp]")
            && e.contains("[default: latentact,hctformer,action-mean]")
    );
    let p = help(&["predict"]);
    assert!(
        p.contains("--contact-point") && p.contains("--image-features") && p.contains("--action")
    );
    let d = help(&["demo"]);
    assert!(d.contains("--quick") && d.contains("[default: demo-out]"));
    let r = help(&["render"]);
    assert!(r.contains("--prediction") && r.contains("--clip") && r.contains("[default: 192]"));
    let b = help(&["benchmark"]);
    assert!(b.contains("[default: task,object,action,scene]"));
}

#[test]
fn demo_and_render_name_what_is_missing() {
    let dir = std::env::temp_dir().join(format!("latentact-demo-cli-{}", std::process::id()));
    let missing = dir.join("no-such-dataset");
    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(["demo", "--quick", "--out"])
        .arg(&dir)
        .arg("--data")
        .arg(&missing)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a missing dataset must fail");
    assert!(err.contains("no-such-dataset"), "{err}");

    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(["render", "--out", "x.png"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--prediction"),
        "{err}"
    );
}
