//! Issue 9 through the binary: every bad input that used to lose work,
//! panic or give a wrong answer without a word now gives a clear error (or
//! the right result). Sizes stay tiny: a 24-clip, 8-frame dataset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use latentact::tensor_io::{write_safetensors, HostTensor};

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
    let dir = std::env::temp_dir().join(format!("latentact-reliability-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn scratch(name: &str) -> PathBuf {
    let p = root().join(name);
    let _ = std::fs::remove_dir_all(&p);
    let _ = std::fs::remove_file(&p);
    p
}

fn run(args: &[&str]) -> Output {
    latentact().args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The command fails (no panic, no signal) with an error containing every
/// one of `needles`.
#[track_caller]
fn fails_with(o: Output, needles: &[&str]) -> String {
    let t = text(&o);
    assert!(!o.status.success(), "expected a failure, got success:\n{t}");
    assert!(
        o.status.code().is_some_and(|c| c != 101),
        "not a clean error exit ({}):\n{t}",
        o.status
    );
    assert!(!t.contains("panicked"), "panic:\n{t}");
    for n in needles {
        assert!(t.contains(n), "error does not mention {n:?}:\n{t}");
    }
    t
}

#[track_caller]
fn succeeds(o: Output) -> String {
    let t = text(&o);
    assert!(o.status.success(), "failed ({}):\n{t}", o.status);
    t
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// 24 clips of 8 frames in shards of 8.
fn dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let ds = scratch("ds");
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
    })
}

/// A one-step HCTFormer run (its folder).
fn hctformer_run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = scratch("hct-run");
        succeeds(run(&[
            "train",
            "hctformer",
            "--data",
            p(dataset()),
            "--preset",
            "tiny",
            "--steps",
            "1",
            "--out",
            p(&out),
        ]));
        out
    })
}

fn f32_tensor(shape: &[usize], data: Vec<f32>) -> HostTensor {
    HostTensor::F32 {
        shape: shape.to_vec(),
        data,
    }
}

fn write(path: &Path, tensors: &[(&str, HostTensor)]) {
    let map: BTreeMap<String, HostTensor> = tensors
        .iter()
        .map(|(n, t)| (n.to_string(), t.clone()))
        .collect();
    write_safetensors(path, &map).unwrap();
}

// ---- 2. bounded sizes --------------------------------------------------

#[test]
fn size_flags_are_bounded_before_anything_is_allocated() {
    let out = scratch("huge");
    let t0 = Instant::now();
    fails_with(
        run(&[
            "data",
            "synth",
            "--clips",
            "1",
            "--frames",
            "4000000000",
            "--out",
            p(&out),
        ]),
        &["--frames", "1..=1000"],
    );
    fails_with(
        run(&[
            "data",
            "synth",
            "--clips",
            "1000000000000",
            "--frames",
            "100000000",
            "--out",
            p(&out),
        ]),
        &["--clips", "1..=1000000"],
    );
    // Each flag in range, the product not: the size check names both and the limit.
    fails_with(
        run(&[
            "data",
            "synth",
            "--clips",
            "1000000",
            "--frames",
            "1000",
            "--out",
            p(&out),
        ]),
        &["--clips 1000000", "--frames 1000", "GiB", "limit"],
    );
    fails_with(
        run(&[
            "data",
            "synth",
            "--clips",
            "30000",
            "--frames",
            "1000",
            "--shard-size",
            "65536",
            "--out",
            p(&out),
        ]),
        &["--shard-size", "limit"],
    );
    fails_with(
        run(&["data", "synth", "--clips", "0", "--out", p(&out)]),
        &["--clips", "1..="],
    );
    let ds = p(dataset());
    // One out-of-range training flag at a time.
    for (flag, value, expected) in [
        (
            "--batch-size",
            "100000000",
            &["--batch-size", "1..=4096"][..],
        ),
        ("--epochs", "0", &["--epochs"][..]),
        ("--weight-decay", "11", &["--weight-decay", "[0, 10]"][..]),
        ("--patience", "0", &["--patience"][..]),
        ("--lr-step", "0", &["--lr-step"][..]),
        ("--lr-gamma", "1.5", &["--lr-gamma", "(0, 1]"][..]),
        ("--lr-gamma", "0", &["--lr-gamma", "(0, 1]"][..]),
        ("--text-prior", "on", &["--text-prior", "action"][..]),
    ] {
        fails_with(
            run(&[
                "train",
                "hctformer",
                "--data",
                ds,
                flag,
                value,
                "--out",
                p(&out),
            ]),
            expected,
        );
    }
    fails_with(
        run(&[
            "render",
            "--prediction",
            "x",
            "--size",
            "4000000000",
            "--out",
            "x.png",
        ]),
        &["--size", "16..=4096"],
    );
    assert!(t0.elapsed() < Duration::from_secs(60), "{:?}", t0.elapsed());
    assert!(!out.exists(), "nothing may be written");
}

// ---- 3. data synth --force -------------------------------------------------

#[test]
fn synth_force_replaces_only_a_dataset_and_never_foreign_files() {
    let args = |out: &Path| {
        vec![
            "data".to_string(),
            "synth".into(),
            "--clips".into(),
            "3".into(),
            "--frames".into(),
            "4".into(),
            "--force".into(),
            "--out".into(),
            p(out).into(),
        ]
    };
    // A folder with some other program's manifest.json and a file of the user's.
    let foreign = scratch("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("manifest.json"), "{\"name\": \"my web app\"}").unwrap();
    std::fs::write(foreign.join("thesis.tex"), "precious").unwrap();
    fails_with(
        latentact().args(args(&foreign)).output().unwrap(),
        &["not a valid latentact dataset", "refusing to replace"],
    );
    assert_eq!(
        std::fs::read_to_string(foreign.join("thesis.tex")).unwrap(),
        "precious"
    );
    // A real dataset with a file of the user's added: refused, file kept.
    let ds = scratch("ds-extra");
    succeeds(
        latentact()
            .args(args(&ds).iter().filter(|a| *a != "--force"))
            .output()
            .unwrap(),
    );
    std::fs::write(ds.join("notes.txt"), "mine").unwrap();
    fails_with(
        latentact().args(args(&ds)).output().unwrap(),
        &["notes.txt", "not part of its dataset", "refusing"],
    );
    assert_eq!(
        std::fs::read_to_string(ds.join("notes.txt")).unwrap(),
        "mine"
    );
    // Without the extra file the dataset is replaced.
    std::fs::remove_file(ds.join("notes.txt")).unwrap();
    succeeds(latentact().args(args(&ds)).output().unwrap());
    assert!(ds.join("manifest.json").is_file());
}

// ---- 4. locked output folder ----------------------------------------------

#[test]
fn two_train_runs_cannot_share_an_output_folder() {
    let out = scratch("locked");
    let ds = p(dataset());
    /// Kills run A however the test ends.
    struct KillOnDrop(std::process::Child);
    impl Drop for KillOnDrop {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut a = KillOnDrop(
        latentact()
            .args([
                "train",
                "hctformer",
                "--data",
                ds,
                "--preset",
                "tiny",
                "--epochs",
                "100000",
                "--out",
                p(&out),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let a_pid = a.0.id();
    let lock = out.join(".latentact.lock");
    let t0 = Instant::now();
    while !std::fs::read_to_string(&lock).is_ok_and(|s| s.contains(&a_pid.to_string())) {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "run A never took the lock"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let b = run(&[
        "train",
        "hctformer",
        "--data",
        ds,
        "--preset",
        "tiny",
        "--steps",
        "1",
        "--out",
        p(&out),
    ]);
    a.0.kill().unwrap();
    a.0.wait().unwrap();
    fails_with(b, &["in use by another run", &format!("pid {a_pid}")]);
    // A's SIGKILL left its lock file: a stale lock, taken over.
    assert!(lock.exists());
    let t = succeeds(run(&[
        "train",
        "hctformer",
        "--data",
        ds,
        "--preset",
        "tiny",
        "--steps",
        "1",
        "--out",
        p(&out),
    ]));
    assert!(t.contains("stale lock"), "{t}");
    assert!(!lock.exists(), "the lock is released on exit");
}

// ---- 5. panics ---------------------------------------------------------------

#[test]
fn bad_numbers_are_errors_not_panics() {
    let ds = p(dataset());
    let out = scratch("budget");
    for v in ["-1", "nan", "inf", "1e300", "0"] {
        let flag = format!("--time-budget={v}");
        fails_with(
            run(&["train", "hctformer", "--data", ds, &flag, "--out", p(&out)]),
            &["--time-budget", "finite"],
        );
        fails_with(
            run(&["benchmark", "--data", ds, &flag, "--out", p(&out)]),
            &["--time-budget", "finite"],
        );
    }
    fails_with(
        run(&[
            "train",
            "hctformer",
            "--data",
            ds,
            "--lr=-1",
            "--out",
            p(&out),
        ]),
        &["--lr", "finite number in (0, 10]"],
    );
    fails_with(run(&["bench", "--seconds=-1"]), &["--seconds", "finite"]);
    assert!(!out.exists());
}

#[test]
fn render_of_an_empty_trajectory_is_an_error() {
    let pred = scratch("empty-pred.safetensors");
    write(
        &pred,
        &[
            ("trajectory", f32_tensor(&[0, 70], vec![])),
            ("contact_logits", f32_tensor(&[0, 778], vec![])),
        ],
    );
    let png = scratch("empty.png");
    fails_with(
        run(&["render", "--prediction", p(&pred), "--out", p(&png)]),
        &["trajectory", "[0, 70]", "no frames"],
    );
}

// ---- 6. silent wrong results ---------------------------------------------------

fn predict_from_features(features: &Path, setting: &str) -> Output {
    let out = scratch(&format!("pred-{setting}"));
    run(&[
        "predict",
        "--data",
        p(dataset()),
        "--preset",
        "tiny",
        "--method",
        "hctformer",
        "--hctformer",
        p(&hctformer_run().join("best.safetensors")),
        "--image-features",
        p(features),
        "--action",
        "open the bottle",
        "--contact-point",
        "0,0,0.4",
        "--setting",
        setting,
        "--out",
        p(&out),
    ])
}

#[test]
fn predict_checks_goal_and_image_features() {
    let only_image = scratch("only-image.safetensors");
    write(
        &only_image,
        &[("image_features", f32_tensor(&[768], vec![0.1; 768]))],
    );
    fails_with(
        predict_from_features(&only_image, "interp"),
        &["--setting interp", "goal_features"],
    );
    let bad_goal = scratch("bad-goal.safetensors");
    write(
        &bad_goal,
        &[
            ("image_features", f32_tensor(&[768], vec![0.1; 768])),
            ("goal_features", f32_tensor(&[700], vec![0.1; 700])),
        ],
    );
    fails_with(
        predict_from_features(&bad_goal, "interp"),
        &["goal_features", "[700]", "768"],
    );
    let mut v = vec![0.1; 768];
    v[17] = f32::NAN;
    let nan = scratch("nan-image.safetensors");
    write(&nan, &[("image_features", f32_tensor(&[768], v))]);
    fails_with(
        predict_from_features(&nan, "forecast"),
        &["image_features", "non-finite", "index 17"],
    );
    // The well-formed file predicts.
    let good = scratch("good.safetensors");
    write(
        &good,
        &[
            ("image_features", f32_tensor(&[768], vec![0.1; 768])),
            ("goal_features", f32_tensor(&[768], vec![0.2; 768])),
        ],
    );
    succeeds(predict_from_features(&good, "interp"));
}

fn kernel(args: &[&str], inp: &Path) -> Output {
    let out = scratch("kernel-out.safetensors");
    latentact()
        .args(["kernel", "run"])
        .args(args)
        .arg("--in")
        .arg(inp)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap()
}

#[test]
fn kernel_run_rejects_bad_labels_unknown_attributes_and_duplicate_names() {
    let ce = scratch("ce.safetensors");
    write(
        &ce,
        &[
            (
                "logits",
                f32_tensor(&[2, 3], vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
            ),
            (
                "labels",
                HostTensor::U32 {
                    shape: vec![2],
                    data: vec![1, 3],
                },
            ),
        ],
    );
    fails_with(
        kernel(&["cross_entropy"], &ce),
        &["label 3", "row 1", "3 classes"],
    );
    let conv = scratch("conv.safetensors");
    write(
        &conv,
        &[
            ("x", f32_tensor(&[1, 1, 4, 4, 4], vec![0.5; 64])),
            ("weight", f32_tensor(&[1, 1, 3, 3, 3], vec![0.1; 27])),
        ],
    );
    fails_with(
        kernel(&["conv3d", "--attr", "dilation=2"], &conv),
        &["no attribute dilation", "padding"],
    );
    fails_with(
        kernel(
            &["conv3d", "--attr", "padding=1", "--attr", "padding=0"],
            &conv,
        ),
        &["padding", "twice"],
    );
    succeeds(kernel(&["conv3d", "--attr", "padding=1"], &conv));

    // Two tensors named "a" in one header.
    let header = r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#;
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(&[0u8; 8]);
    let dup = scratch("dup.safetensors");
    std::fs::write(&dup, &bytes).unwrap();
    fails_with(
        kernel(&["unary", "--op", "relu"], &dup),
        &["\"a\" appears twice"],
    );
}

/// Sets the first f32 of tensor `name` in a safetensors file.
fn poke_f32(path: &Path, name: &str, value: f32) {
    let mut bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let start = header[name]["data_offsets"][0].as_u64().unwrap() as usize + 8 + n;
    bytes[start..start + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn mano_rejects_huge_values() {
    let params = scratch("pose.safetensors");
    let mut pose = vec![0.0; 48];
    pose[5] = 1e30;
    write(&params, &[("pose", f32_tensor(&[1, 48], pose))]);
    let out = scratch("lbs-out.safetensors");
    fails_with(
        run(&["mano", "lbs", "--params", p(&params), "--out", p(&out)]),
        &["pose", "1e30", "[0, 5]"],
    );
    assert!(!out.exists());

    let asset = scratch("mano.safetensors");
    succeeds(run(&["mano", "export", "--out", p(&asset)]));
    succeeds(run(&["mano", "check", p(&asset)]));
    poke_f32(&asset, "v_template", 1e38);
    fails_with(
        run(&["mano", "check", p(&asset)]),
        &["v_template", "beyond", "metres"],
    );
}

#[test]
fn eval_rejects_empty_lists_and_missing_checkpoint_folders() {
    let out = scratch("eval-out");
    let ds = p(dataset());
    fails_with(
        run(&[
            "eval",
            "--data",
            ds,
            "--preset",
            "tiny",
            "--settings",
            "",
            "--out",
            p(&out),
        ]),
        &["--settings", "empty"],
    );
    fails_with(
        run(&[
            "eval",
            "--data",
            ds,
            "--preset",
            "tiny",
            "--methods",
            ",",
            "--out",
            p(&out),
        ]),
        &["--methods", "empty"],
    );
    let missing = root().join("no-such-run");
    fails_with(
        run(&[
            "eval",
            "--data",
            ds,
            "--preset",
            "tiny",
            "--checkpoints",
            p(&missing),
            "--out",
            p(&out),
        ]),
        &["--checkpoints", "no-such-run", "no such folder"],
    );
    // A run folder without the stage a method needs names the file.
    let partial = scratch("partial-run");
    std::fs::create_dir_all(partial.join("hctformer")).unwrap();
    fails_with(
        run(&[
            "eval",
            "--data",
            ds,
            "--preset",
            "tiny",
            "--methods",
            "latentact",
            "--checkpoints",
            p(&partial),
            "--out",
            p(&out),
        ]),
        &[
            "LatentAct needs the intercode checkpoint",
            "intercode/best.safetensors",
        ],
    );
}

// ---- 7. checkpoint integrity ------------------------------------------------------

#[test]
fn damaged_or_mislabelled_checkpoints_are_refused() {
    let best = hctformer_run().join("best.safetensors");
    let damaged = scratch("damaged.safetensors");
    let mut bytes = std::fs::read(&best).unwrap();
    let i = bytes.len() - 1000;
    bytes[i] ^= 0x40;
    std::fs::write(&damaged, &bytes).unwrap();
    let pred = |ckpt: &Path| {
        let out = scratch("pred-ckpt");
        run(&[
            "predict",
            "--data",
            p(dataset()),
            "--preset",
            "tiny",
            "--method",
            "hctformer",
            "--hctformer",
            p(ckpt),
            "--clip",
            "0",
            "--out",
            p(&out),
        ])
    };
    fails_with(pred(&damaged), &["damaged.safetensors", "content hash"]);
    let out = scratch("eval-damaged");
    fails_with(
        run(&[
            "eval",
            "--data",
            p(dataset()),
            "--preset",
            "tiny",
            "--methods",
            "hctformer",
            "--hctformer",
            p(&damaged),
            "--out",
            p(&out),
        ]),
        &["damaged.safetensors", "content hash"],
    );
    // The same weights as another model's checkpoint: extra.model is checked.
    let intercode = scratch("ic-run");
    succeeds(run(&[
        "train",
        "intercode",
        "--data",
        p(dataset()),
        "--preset",
        "tiny",
        "--steps",
        "1",
        "--out",
        p(&intercode),
    ]));
    fails_with(
        pred(&intercode.join("best.safetensors")),
        &["written for model intercode, not hctformer"],
    );
    succeeds(pred(&best));

    // A damaged last.safetensors stops a resume with the same message.
    let run_dir = scratch("resume-damaged");
    let ds = p(dataset());
    succeeds(run(&[
        "train",
        "hctformer",
        "--data",
        ds,
        "--preset",
        "tiny",
        "--steps",
        "1",
        "--out",
        p(&run_dir),
    ]));
    let last = run_dir.join("last.safetensors");
    let mut bytes = std::fs::read(&last).unwrap();
    let i = bytes.len() / 2;
    bytes[i] ^= 1;
    std::fs::write(&last, &bytes).unwrap();
    fails_with(
        run(&[
            "train",
            "hctformer",
            "--data",
            ds,
            "--preset",
            "tiny",
            "--steps",
            "2",
            "--resume",
            "--out",
            p(&run_dir),
        ]),
        &["last.safetensors", "content hash"],
    );
}

// ---- 8. messages ------------------------------------------------------------------

#[test]
fn an_empty_train_split_says_so() {
    let ds = scratch("empty-train");
    let src = dataset();
    std::fs::create_dir_all(&ds).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), ds.join(e.file_name())).unwrap();
    }
    let path = ds.join("manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    m["splits"]["kinds"]["task"]["train"] = serde_json::json!([]);
    std::fs::write(&path, serde_json::to_string(&m).unwrap()).unwrap();
    let out = scratch("empty-train-out");
    fails_with(
        run(&[
            "train",
            "hctformer",
            "--data",
            p(&ds),
            "--preset",
            "tiny",
            "--out",
            p(&out),
        ]),
        &["split task", "empty train part"],
    );
}

#[test]
fn bench_reports_its_spread_and_compares_with_a_baseline() {
    let o = run(&[
        "bench",
        "--filter",
        "layernorm",
        "--seconds",
        "0.05",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let first = String::from_utf8(o.stdout).unwrap();
    let r: serde_json::Value = serde_json::from_str(first.lines().next().unwrap()).unwrap();
    let (p10, ms, p90) = (
        r["p10_ms"].as_f64().unwrap(),
        r["ms"].as_f64().unwrap(),
        r["p90_ms"].as_f64().unwrap(),
    );
    assert!(p10 <= ms && ms <= p90, "{r}");
    assert!(r["samples"].as_u64().unwrap() >= 3, "{r}");
    assert!(
        r["gbps"].as_f64().unwrap() > 0.0,
        "layernorm states its bytes: {r}"
    );
    assert!(!r["revision"].as_str().unwrap().is_empty(), "{r}");
    // The row kernel the case ran, by family.
    let ran = r["variant"]["layernorm"]
        .as_array()
        .expect("variant.layernorm");
    assert_eq!(ran.len(), 1, "{r}");

    let base = scratch("bench-baseline.jsonl");
    std::fs::write(&base, &first).unwrap();
    let o = run(&[
        "bench",
        "--filter",
        "layernorm",
        "--seconds",
        "0.05",
        "--json",
        "--baseline",
        base.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(String::from_utf8(o.stdout).unwrap().lines().next().unwrap()).unwrap();
    let ratio = r["ratio"].as_f64().unwrap();
    assert_eq!(r["baseline_ms"].as_f64().unwrap(), ms);
    assert!((ratio - r["ms"].as_f64().unwrap() / ms).abs() < 1e-9, "{r}");

    std::fs::write(&base, "{\"name\": \"layernorm\"}\n").unwrap();
    fails_with(
        run(&[
            "bench",
            "--filter",
            "layernorm",
            "--baseline",
            base.to_str().unwrap(),
        ]),
        &["bench-baseline.jsonl", "line 1", "name, shape and ms"],
    );
}

#[test]
fn bench_variant_forces_and_records_the_variant() {
    for forced in ["lanes", "rows"] {
        let spec = format!("layernorm={forced}");
        let o = run(&[
            "bench",
            "--filter",
            "layernorm",
            "--seconds",
            "0.02",
            "--json",
            "--variant",
            &spec,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8(o.stdout).unwrap();
        assert!(out.lines().count() >= 1, "{out}");
        for line in out.lines() {
            let r: serde_json::Value = serde_json::from_str(line).unwrap();
            assert_eq!(
                r["variant"]["layernorm"],
                serde_json::json!([forced]),
                "{r}"
            );
        }
        // The text lines carry it in the override's syntax.
        let o = run(&[
            "bench",
            "--filter",
            "layernorm",
            "--seconds",
            "0.02",
            "--variant",
            &spec,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let t = text(&o);
        assert!(t.contains(&format!("variants forced: {spec}")), "{t}");
        assert!(t.lines().skip(1).all(|l| l.contains(&spec)), "{t}");
    }
    fails_with(
        run(&[
            "bench",
            "--filter",
            "layernorm",
            "--variant",
            "layernorm=fast",
        ]),
        &[
            "unknown layernorm variant \"fast\"",
            "lanes, rows, subgroup",
        ],
    );
    fails_with(
        run(&["bench", "--filter", "layernorm", "--variant", "lay=rows"]),
        &[
            "unknown kernel family \"lay\"",
            "matmul=naive|tiled|register|subgroup",
        ],
    );
    // LATENTACT_VARIANT is the same override, read by the CLI.
    let o = latentact()
        .args(["bench", "--filter", "layernorm", "--seconds", "0.02"])
        .env("LATENTACT_VARIANT", "layernorm=bogus")
        .output()
        .unwrap();
    fails_with(
        o,
        &["LATENTACT_VARIANT", "unknown layernorm variant \"bogus\""],
    );
}
