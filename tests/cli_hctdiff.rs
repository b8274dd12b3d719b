//! HCTDiff through the binary: `train hctdiff` into a run folder, then
//! `eval --methods hctdiff --checkpoints RUN` writes its rows to
//! metrics.json; a run folder without it names the missing checkpoint.

mod cli_common;
use cli_common::{fresh_root, p, run, succeeds, synth_small, text};

#[test]
fn train_hctdiff_then_eval_writes_its_rows() {
    let root = fresh_root("cli-hctdiff");
    let ds = synth_small(&root);
    let help = succeeds(run(&["train", "--help"]));
    assert!(help.contains("hctdiff"), "{help}");

    let run_dir = root.join("run");
    let out = succeeds(run(&[
        "train",
        "hctdiff",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--steps",
        "3",
        "--out",
        p(&run_dir.join("hctdiff")),
    ]));
    assert!(out.contains("hctdiff: 3 steps"), "{out}");
    assert!(run_dir.join("hctdiff/best.safetensors").is_file());

    let eval_dir = root.join("eval");
    let out = succeeds(run(&[
        "eval",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--methods",
        "hctdiff",
        "--checkpoints",
        p(&run_dir),
        "--out",
        p(&eval_dir),
    ]));
    assert!(out.contains("HCTDiff"), "{out}");
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(eval_dir.join("metrics.json")).unwrap()).unwrap();
    let rows: Vec<&serde_json::Value> = metrics["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["method"] == "HCTDiff")
        .collect();
    assert_eq!(rows.len(), 4, "{metrics:#}");
    for r in rows {
        for key in ["mpjpe_cm", "pa_mpjpe_cm", "f1"] {
            assert!(r[key].as_f64().is_some_and(f64::is_finite), "{key}: {r}");
        }
    }

    // A run folder without the stage names the file.
    let empty = root.join("empty-run");
    std::fs::create_dir_all(&empty).unwrap();
    let o = run(&[
        "eval",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--methods",
        "hctdiff",
        "--checkpoints",
        p(&empty),
        "--out",
        p(&eval_dir),
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("HCTDiff needs the hctdiff checkpoint")
            && t.contains("hctdiff/best.safetensors"),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
