//! LatentAct-Diff through the binary: `train latentact-diff` into a run folder, then
//! `eval --methods latentact-diff --checkpoints RUN` writes its rows to
//! metrics.json; it needs InterCode (trained first into the same run), and
//! a run folder without its own checkpoint names the missing file.

mod cli_common;
use cli_common::{fresh_root, p, run, succeeds, synth_small, text};

#[test]
fn train_latentact_diff_then_eval_writes_its_rows() {
    let root = fresh_root("cli-latentact-diff");
    let ds = synth_small(&root);
    let help = succeeds(run(&["train", "--help"]));
    assert!(help.contains("latentact-diff"), "{help}");

    let run_dir = root.join("run");
    succeeds(run(&[
        "train",
        "intercode",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--steps",
        "3",
        "--out",
        p(&run_dir.join("intercode")),
    ]));
    let ic = run_dir.join("intercode/best.safetensors");
    let out = succeeds(run(&[
        "train",
        "latentact-diff",
        "--intercode",
        p(&ic),
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--steps",
        "3",
        "--out",
        p(&run_dir.join("latentact-diff")),
    ]));
    assert!(out.contains("latentact-diff: 3 steps"), "{out}");
    assert!(run_dir.join("latentact-diff/best.safetensors").is_file());

    let eval_dir = root.join("eval");
    let out = succeeds(run(&[
        "eval",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--methods",
        "latentact-diff",
        "--checkpoints",
        p(&run_dir),
        "--out",
        p(&eval_dir),
    ]));
    assert!(out.contains("LatentAct-Diff"), "{out}");
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(eval_dir.join("metrics.json")).unwrap()).unwrap();
    let rows: Vec<&serde_json::Value> = metrics["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["method"] == "LatentAct-Diff")
        .collect();
    assert_eq!(rows.len(), 4, "{metrics:#}");
    for r in rows {
        for key in ["mpjpe_cm", "pa_mpjpe_cm", "f1"] {
            assert!(r[key].as_f64().is_some_and(f64::is_finite), "{key}: {r}");
        }
    }

    // A run folder with InterCode alone names the missing file.
    let empty = root.join("intercode-only-run");
    std::fs::create_dir_all(empty.join("intercode")).unwrap();
    std::fs::copy(&ic, empty.join("intercode/best.safetensors")).unwrap();
    let o = run(&[
        "eval",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--methods",
        "latentact-diff",
        "--checkpoints",
        p(&empty),
        "--out",
        p(&eval_dir),
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("LatentAct-Diff needs the latentact-diff checkpoint")
            && t.contains("latentact-diff/best.safetensors"),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
