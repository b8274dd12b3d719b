//! `latentact kernel run` end to end: named tensors in a safetensors file in,
//! outputs out, checked against the reference; and its error messages.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

use latentact::tensor_io::{read_safetensors, write_safetensors, HostTensor};

fn latentact() -> Command {
    Command::new(env!("CARGO_BIN_EXE_latentact"))
}

/// `latentact kernel run ARGS --in IN [--backward GRAD] --out OUT`.
fn kernel_run(args: &[&str], inp: &Path, backward: Option<&Path>, out: &Path) -> Output {
    let mut cmd = latentact();
    cmd.args(["kernel", "run"]).args(args).arg("--in").arg(inp);
    if let Some(g) = backward {
        cmd.arg("--backward").arg(g);
    }
    cmd.arg("--out").arg(out).output().unwrap()
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn binary_add_through_files() {
    let a = common::rand_vec(6, 1);
    let b = common::rand_vec(3, 2);
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "a".to_string(),
        HostTensor::F32 {
            shape: vec![2, 3],
            data: a.clone(),
        },
    );
    inputs.insert(
        "b".to_string(),
        HostTensor::F32 {
            shape: vec![3],
            data: b.clone(),
        },
    );
    let inp = scratch("add_in.safetensors");
    let out = scratch("add_out.safetensors");
    write_safetensors(&inp, &inputs).unwrap();
    let status = kernel_run(&["binary", "--op", "add"], &inp, None, &out);
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let got = read_safetensors(&out).unwrap();
    let (want, shape) = latentact_reference::elementwise::binary(&a, &[2, 3], &b, &[3], "add");
    match &got["y"] {
        HostTensor::F32 { shape: s, data } => {
            assert_eq!(s, &shape);
            common::assert_close("kernel run add", data, &want, 1e-6, 1e-6);
        }
        other => panic!("unexpected output {other:?}"),
    }
}

#[test]
fn missing_input_and_unknown_kernel_are_clear_errors() {
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "a".to_string(),
        HostTensor::F32 {
            shape: vec![2],
            data: vec![1.0, 2.0],
        },
    );
    let inp = scratch("missing_in.safetensors");
    let out = scratch("missing_out.safetensors");
    write_safetensors(&inp, &inputs).unwrap();
    let r = kernel_run(&["binary"], &inp, None, &out);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(err.contains("\"b\"") && err.contains("missing"), "{err}");
    assert!(!out.exists(), "no output may be written on failure");

    let r = kernel_run(&["no_such_op"], &inp, None, &out);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && err.contains("unknown kernel") && err.contains("binary"),
        "{err}"
    );
}

#[test]
fn truncated_input_file_is_a_clear_error() {
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "x".to_string(),
        HostTensor::F32 {
            shape: vec![64],
            data: vec![0.5; 64],
        },
    );
    let inp = scratch("trunc_in.safetensors");
    write_safetensors(&inp, &inputs).unwrap();
    let bytes = std::fs::read(&inp).unwrap();
    std::fs::write(&inp, &bytes[..bytes.len() - 10]).unwrap();
    let out = scratch("trunc_out.safetensors");
    let r = kernel_run(&["unary"], &inp, None, &out);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && err.contains("trunc_in.safetensors") && err.contains("safetensors"),
        "{err}"
    );
}

#[test]
fn backward_of_broadcast_mul_through_files() {
    let a = common::rand_vec(6, 3);
    let b = common::rand_vec(3, 4);
    let g = common::rand_vec(6, 5);
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "a".to_string(),
        HostTensor::F32 {
            shape: vec![2, 3],
            data: a.clone(),
        },
    );
    inputs.insert(
        "b".to_string(),
        HostTensor::F32 {
            shape: vec![3],
            data: b.clone(),
        },
    );
    let mut grads = BTreeMap::new();
    grads.insert(
        "y".to_string(),
        HostTensor::F32 {
            shape: vec![2, 3],
            data: g.clone(),
        },
    );
    let (inp, gp, out) = (
        scratch("bw_in.safetensors"),
        scratch("bw_grad.safetensors"),
        scratch("bw_out.safetensors"),
    );
    write_safetensors(&inp, &inputs).unwrap();
    write_safetensors(&gp, &grads).unwrap();
    let r = kernel_run(&["binary", "--op", "mul"], &inp, Some(&gp), &out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let got = read_safetensors(&out).unwrap();
    let want_a: Vec<f32> = (0..6).map(|i| g[i] * b[i % 3]).collect();
    let want_b: Vec<f32> = (0..3).map(|j| g[j] * a[j] + g[j + 3] * a[j + 3]).collect();
    let data = |k: &str| match &got[k] {
        HostTensor::F32 { data, .. } => data.clone(),
        other => panic!("{other:?}"),
    };
    common::assert_close("grad.a", &data("grad.a"), &want_a, 1e-6, 1e-5);
    common::assert_close("grad.b", &data("grad.b"), &want_b, 1e-6, 1e-5);
    assert!(got.contains_key("y"));
}

#[test]
fn matmul_backward_through_files_matches_reference() {
    use latentact_reference::matmul_backward::{backward, Dims};
    let (m, k, n) = (5, 7, 3);
    let a = common::rand_vec(m * k, 11);
    let b = common::rand_vec(n * k, 12);
    let bias = common::rand_vec(n, 13);
    let g = common::rand_vec(m * n, 14);
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "a".to_string(),
        HostTensor::F32 {
            shape: vec![m, k],
            data: a.clone(),
        },
    );
    inputs.insert(
        "b".to_string(),
        HostTensor::F32 {
            shape: vec![n, k],
            data: b.clone(),
        },
    );
    inputs.insert(
        "bias".to_string(),
        HostTensor::F32 {
            shape: vec![n],
            data: bias.clone(),
        },
    );
    let mut grads = BTreeMap::new();
    grads.insert(
        "y".to_string(),
        HostTensor::F32 {
            shape: vec![m, n],
            data: g.clone(),
        },
    );
    let (inp, gp, out) = (
        scratch("mm_in.safetensors"),
        scratch("mm_grad.safetensors"),
        scratch("mm_out.safetensors"),
    );
    write_safetensors(&inp, &inputs).unwrap();
    write_safetensors(&gp, &grads).unwrap();
    let r = kernel_run(
        &["matmul", "--trans-b", "--activation", "tanh"],
        &inp,
        Some(&gp),
        &out,
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let got = read_safetensors(&out).unwrap();
    let d = Dims {
        batch: 1,
        m,
        k,
        n,
        trans_a: false,
        trans_b: true,
        a_batched: false,
        b_batched: false,
    };
    let (da, db, dbias) = backward(&a, &b, Some(&bias), &g, &d, "tanh");
    for (name, want) in [("grad.a", &da), ("grad.b", &db), ("grad.bias", &dbias)] {
        match &got[name] {
            HostTensor::F32 { data, .. } => common::assert_close(name, data, want, 1e-5, 1e-4),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn backward_of_an_op_without_one_is_a_clear_error() {
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "logits".to_string(),
        HostTensor::F32 {
            shape: vec![2, 3],
            data: vec![0.0; 6],
        },
    );
    let (inp, out) = (scratch("nb_in.safetensors"), scratch("nb_out.safetensors"));
    write_safetensors(&inp, &inputs).unwrap();
    let r = kernel_run(&["gumbel_max"], &inp, Some(&inp), &out);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && err.contains("has no backward") && err.contains("matmul"),
        "{err}"
    );
}

#[test]
fn negative_axes_count_from_the_end_forward_and_backward() {
    // permute and transpose of x [2, 3, 4] with negative axes give what their
    // positive twins give, outputs and gradients alike.
    let x = common::rand_vec(24, 11);
    let inp = scratch("neg_in.safetensors");
    write_safetensors(
        &inp,
        &BTreeMap::from([(
            "x".to_string(),
            HostTensor::F32 {
                shape: vec![2, 3, 4],
                data: x,
            },
        )]),
    )
    .unwrap();
    let gp = scratch("neg_grad.safetensors");
    write_safetensors(
        &gp,
        &BTreeMap::from([(
            "y".to_string(),
            HostTensor::F32 {
                shape: vec![4, 2, 3],
                data: common::rand_vec(24, 12),
            },
        )]),
    )
    .unwrap();
    let run = |attrs: &[&str], tag: &str| {
        let out = scratch(&format!("neg_out_{tag}.safetensors"));
        let mut args = vec!["permute"];
        for a in attrs {
            args.extend(["--attr", a]);
        }
        let r = kernel_run(&args, &inp, Some(&gp), &out);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        read_safetensors(&out).unwrap()
    };
    assert_eq!(run(&["perm=-1,0,-2"], "neg"), run(&["perm=2,0,1"], "pos"));
    let out = scratch("neg_bad.safetensors");
    let r = kernel_run(&["slice", "--attr", "axis=-4"], &inp, None, &out);
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("axis -4") && err.contains("[2, 3, 4]"),
        "{err}"
    );
}
