//! The official code's choices as `train` options, on real models through
//! the binary.
//! - `--contact-unknown volume` (the learned input volume for a missing
//!   contact point) with `--contact-volume vertices` (a Gaussian at every
//!   contact vertex): the checkpoint holds `contact_module.unknown_contact`
//!   and says `contact_volume = vertices`, `eval` reads both from it without
//!   a flag, a resume with the other unknown is refused naming the
//!   parameter, and bad values name themselves.
//! - `--setting forecast-nohand` (one model per setting): every training and
//!   validation sample takes that setting, the checkpoint info says so, a
//!   resume with another setting is refused, and InterCode refuses one.

mod cli_common;
use cli_common::{fresh_root, p, run, succeeds, synth_small, text};

#[test]
fn train_with_the_official_unknown_volume_then_eval_without_a_flag() {
    let root = fresh_root("cli-contact-unknown");
    let ds = synth_small(&root);
    let run_dir = root.join("run");
    let model_dir = run_dir.join("hctformer");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "hctformer",
            "--data",
            p(&ds),
            "--preset",
            "tiny",
            "--out",
            p(&model_dir),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let out = succeeds(train(&[
        "--steps",
        "3",
        "--contact-unknown",
        "volume",
        "--contact-volume",
        "vertices",
    ]));
    assert!(out.contains("hctformer: 3 steps"), "{out}");
    let (stored, info) = latentact::checkpoint::read(&model_dir.join("best.safetensors")).unwrap();
    assert_eq!(
        stored.tensors["contact_module.unknown_contact"].shape,
        vec![16, 16, 16]
    );
    assert!(!stored.tensors.contains_key("contact_module.unknown"));
    assert_eq!(info.extra["contact_unknown"], "volume");
    assert_eq!(info.extra["contact_volume"], "vertices");

    let eval_dir = root.join("eval");
    let out = succeeds(run(&[
        "eval",
        "--data",
        p(&ds),
        "--preset",
        "tiny",
        "--methods",
        "hctformer",
        "--checkpoints",
        p(&run_dir),
        "--out",
        p(&eval_dir),
    ]));
    assert!(out.contains("HCTFormer"), "{out}");
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(eval_dir.join("metrics.json")).unwrap()).unwrap();
    let rows = metrics["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| {
            r["method"] == "HCTFormer" && r["mpjpe_cm"].as_f64().is_some_and(f64::is_finite)
        })
        .count();
    assert_eq!(rows, 4, "{metrics:#}");

    // Resuming with our stand-in instead is refused, naming the parameter.
    let o = train(&["--resume", "--steps", "5"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("contact_module.unknown_contact"), "{t}");

    let o = train(&["--steps", "3", "--contact-volume", "mesh"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("\"mesh\"") && t.contains("centroid or vertices"),
        "{t}"
    );
    let o = train(&["--steps", "3", "--contact-unknown", "vector"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("\"vector\"") && t.contains("features or volume"),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn train_for_one_setting_records_it_and_resume_checks_it() {
    let root = fresh_root("cli-setting");
    let ds = synth_small(&root);
    let train = |model: &str, extra: &[&str]| {
        let out = root.join(model);
        let mut args = vec![
            "train",
            model,
            "--data",
            p(&ds),
            "--preset",
            "tiny",
            "--out",
            p(&out),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    succeeds(train(
        "hctformer",
        &["--steps", "2", "--setting", "forecast-nohand"],
    ));
    let (_, info) = latentact::checkpoint::read(&root.join("hctformer/last.safetensors")).unwrap();
    assert_eq!(info.extra["trained_for"], "forecast-nohand");
    // The default is one model for all settings.
    succeeds(train("hctformer", &["--steps", "2"]));
    let (_, info) = latentact::checkpoint::read(&root.join("hctformer/last.safetensors")).unwrap();
    assert_eq!(info.extra["trained_for"], "all");

    let o = train(
        "hctformer",
        &["--steps", "3", "--resume", "--setting", "interp-hand"],
    );
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("trained_for = all") && t.contains("interp-hand"),
        "{t}"
    );

    let o = train("intercode", &["--steps", "2", "--setting", "interp-hand"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("InterCode trains without a setting"), "{t}");

    let o = train("hctformer", &["--steps", "2", "--setting", "forecast"]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("\"forecast\" is not a training setting"), "{t}");
    let _ = std::fs::remove_dir_all(&root);
}
