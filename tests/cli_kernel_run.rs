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
        !r.status.success()
            && err.contains("gumbel_max has no backward")
            && err.contains("integer index"),
        "{err}"
    );
    // `kernel list` says so too.
    let list = latentact().args(["kernel", "list"]).output().unwrap();
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(
        text.contains("(no --backward: its only output is an integer index"),
        "{text}"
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

fn f32t(shape: &[usize], data: Vec<f32>) -> HostTensor {
    HostTensor::F32 {
        shape: shape.to_vec(),
        data,
    }
}

fn u32t(shape: &[usize], data: Vec<u32>) -> HostTensor {
    HostTensor::U32 {
        shape: shape.to_vec(),
        data,
    }
}

/// Writes `inputs` and `grads` (if any), runs `kernel run ARGS`, and returns
/// the outputs, or the stderr of a failure.
fn run_files(
    tag: &str,
    args: &[&str],
    inputs: &[(&str, HostTensor)],
    grads: Option<&[(&str, HostTensor)]>,
) -> Result<BTreeMap<String, HostTensor>, String> {
    let to_map = |v: &[(&str, HostTensor)]| -> BTreeMap<String, HostTensor> {
        v.iter().map(|(k, t)| (k.to_string(), t.clone())).collect()
    };
    let (inp, gp, out) = (
        scratch(&format!("{tag}_in.safetensors")),
        scratch(&format!("{tag}_grad.safetensors")),
        scratch(&format!("{tag}_out.safetensors")),
    );
    write_safetensors(&inp, &to_map(inputs)).unwrap();
    if let Some(g) = grads {
        write_safetensors(&gp, &to_map(g)).unwrap();
    }
    let _ = std::fs::remove_file(&out);
    let r = kernel_run(args, &inp, grads.map(|_| gp.as_path()), &out);
    if !r.status.success() {
        return Err(String::from_utf8_lossy(&r.stderr).into_owned());
    }
    Ok(read_safetensors(&out).unwrap())
}

fn f32_of(out: &BTreeMap<String, HostTensor>, name: &str) -> (Vec<usize>, Vec<f32>) {
    match out.get(name) {
        Some(HostTensor::F32 { shape, data }) => (shape.clone(), data.clone()),
        other => panic!(
            "{name}: {other:?} (outputs {:?})",
            out.keys().collect::<Vec<_>>()
        ),
    }
}

#[test]
fn conv3d_with_stride_forward_and_backward_through_files() {
    use latentact_reference::{conv3d::conv3d_strided, conv3d_backward::conv3d_backward_strided};
    let (xs, ws) = ([1usize, 2, 7, 6, 5], [3usize, 2, 3, 3, 3]);
    let x = common::rand_vec(xs.iter().product(), 21);
    let w = common::rand_vec(ws.iter().product(), 22);
    let b = common::rand_vec(3, 23);
    let stride = [2, 1, 2];
    let (y, ys) = conv3d_strided(&x, xs, &w, ws, Some(&b), 1, stride, false);
    let g = common::rand_vec(y.len(), 24);
    let inputs = [
        ("x", f32t(&xs, x.clone())),
        ("weight", f32t(&ws, w.clone())),
        ("bias", f32t(&[3], b.clone())),
    ];
    let args = ["conv3d", "--attr", "padding=1", "--attr", "stride=2,1,2"];
    let out = run_files(
        "conv_s",
        &args,
        &inputs,
        Some(&[("y", f32t(&ys, g.clone()))]),
    )
    .unwrap();
    let (shape, got_y) = f32_of(&out, "y");
    assert_eq!(shape, ys.to_vec());
    common::assert_close("y", &got_y, &y, 5e-5, 1e-5);
    let (dx, dw, db) = conv3d_backward_strided(&x, xs, &w, ws, &g, 1, stride);
    common::assert_close("grad.x", &f32_of(&out, "grad.x").1, &dx, 1e-4, 1e-4);
    common::assert_close(
        "grad.weight",
        &f32_of(&out, "grad.weight").1,
        &dw,
        1e-4,
        1e-4,
    );
    common::assert_close("grad.bias", &f32_of(&out, "grad.bias").1, &db, 1e-4, 1e-4);
    // One stride for all axes, forward only; a bad stride and an unknown
    // attribute are errors naming them.
    let out = run_files("conv_s1", &["conv3d", "--attr", "stride=3"], &inputs, None).unwrap();
    assert_eq!(f32_of(&out, "y").0, vec![1, 3, 2, 2, 1]);
    let err = run_files(
        "conv_s2",
        &["conv3d", "--attr", "stride=2,2"],
        &inputs,
        None,
    )
    .unwrap_err();
    assert!(err.contains("stride") && err.contains("three"), "{err}");
    let err = run_files(
        "conv_s3",
        &["conv3d", "--attr", "dilation=2"],
        &inputs,
        Some(&[("y", f32t(&ys, g))]),
    )
    .unwrap_err();
    assert!(err.contains("no attribute dilation"), "{err}");
}

#[test]
fn maxpool3d_backward_through_files() {
    use latentact_reference::{maxpool3d::maxpool3d, maxpool3d_backward::maxpool3d_backward};
    let xs = [1usize, 2, 4, 5, 6];
    let x = common::rand_vec(xs.iter().product(), 31);
    let (y, idx, ys) = maxpool3d(&x, xs);
    let g = common::rand_vec(y.len(), 32);
    let inputs = [("x", f32t(&xs, x.clone()))];
    let out = run_files(
        "pool",
        &["maxpool3d"],
        &inputs,
        Some(&[("y", f32t(&ys, g.clone()))]),
    )
    .unwrap();
    common::assert_close("y", &f32_of(&out, "y").1, &y, 0.0, 0.0);
    match &out["indices"] {
        HostTensor::U32 { data, .. } => assert_eq!(data, &idx),
        other => panic!("{other:?}"),
    }
    let want = maxpool3d_backward(&g, &idx, xs);
    common::assert_close("grad.x", &f32_of(&out, "grad.x").1, &want, 0.0, 0.0);
    // The indices are integers: a gradient for them is an error naming them.
    let err = run_files(
        "pool_bad",
        &["maxpool3d"],
        &inputs,
        Some(&[("indices", f32t(&ys, g))]),
    )
    .unwrap_err();
    assert!(
        err.contains("\"indices\"") && err.contains("no gradient"),
        "{err}"
    );
}

#[test]
fn slice_step_and_gather_elements_with_negative_axes_through_files() {
    use latentact_reference::{shape, shape_backward};
    let xs = [3usize, 7];
    let x = common::rand_vec(21, 41);
    // x[:, -5::2] = x[:, 2:7:2] along axis -1.
    let (y, ys) = shape::slice_step(&x, &xs, 1, 2, 7, 2);
    let g = common::rand_vec(y.len(), 42);
    let out = run_files(
        "slice_step",
        &[
            "slice", "--axis", "-1", "--attr", "start=-5", "--attr", "step=2",
        ],
        &[("x", f32t(&xs, x.clone()))],
        Some(&[("y", f32t(&ys, g.clone()))]),
    )
    .unwrap();
    assert_eq!(f32_of(&out, "y"), (ys.clone(), y));
    let want = shape_backward::slice_step_backward(&g, &xs, 1, 2, 7, 2);
    assert_eq!(f32_of(&out, "grad.x").1, want);
    let err = run_files(
        "slice_step0",
        &["slice", "--attr", "step=0"],
        &[("x", f32t(&xs, x.clone()))],
        None,
    )
    .unwrap_err();
    assert!(err.contains("step must be positive"), "{err}");

    // torch.gather along axis -1 with repeated indices.
    let is = [3usize, 4];
    let idx = vec![0u32, 6, 6, 1, 2, 2, 2, 5, 3, 0, 4, 6];
    let yg = shape::gather_elements(&x, &xs, 1, &idx, &is);
    let gg = common::rand_vec(12, 43);
    let inputs = [
        ("x", f32t(&xs, x.clone())),
        ("index", u32t(&is, idx.clone())),
    ];
    let out = run_files(
        "gather_el",
        &["gather_elements", "--axis", "-1"],
        &inputs,
        Some(&[("y", f32t(&is, gg.clone()))]),
    )
    .unwrap();
    assert_eq!(f32_of(&out, "y"), (is.to_vec(), yg));
    let want = shape_backward::gather_elements_backward(&gg, &xs, 1, &idx, &is);
    common::assert_close("grad.x", &f32_of(&out, "grad.x").1, &want, 1e-7, 1e-6);
    assert!(
        !out.contains_key("grad.index"),
        "an integer index gets no gradient"
    );
    // An index out of range is an error naming it.
    let bad = [("x", f32t(&xs, x)), ("index", u32t(&[1, 1], vec![7]))];
    let err = run_files(
        "gather_el_bad",
        &["gather_elements", "--axis", "-1"],
        &bad,
        None,
    )
    .unwrap_err();
    assert!(err.contains("index 7") && err.contains("size 7"), "{err}");
}

#[test]
fn loss_reductions_through_files() {
    use latentact_reference::loss;
    let x = common::rand_vec(10, 51);
    let t = common::rand_vec(10, 52);
    let inputs = [
        ("x", f32t(&[2, 5], x.clone())),
        ("target", f32t(&[2, 5], t.clone())),
    ];
    for red in ["none", "mean", "sum"] {
        let want: Vec<f32> = loss::pointwise_loss("smooth_l1", &x, &t, 0.3, red)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let ls: Vec<usize> = if red == "none" { vec![2, 5] } else { vec![1] };
        let up = common::rand_vec(want.len(), 53);
        let reduction = format!("reduction={red}");
        let args = [
            "loss",
            "--attr",
            "kind=smooth_l1",
            "--attr",
            "beta=0.3",
            "--attr",
            &reduction,
        ];
        let out = run_files(
            "loss_red",
            &args,
            &inputs,
            Some(&[("loss", f32t(&ls, up.clone()))]),
        )
        .unwrap();
        assert_eq!(f32_of(&out, "loss").0, ls, "{red}");
        common::assert_close(red, &f32_of(&out, "loss").1, &want, 1e-6, 1e-5);
        let dx = loss::pointwise_loss_grad("smooth_l1", &x, &t, 0.3, red, &up);
        common::assert_close(
            &format!("{red} grad.x"),
            &f32_of(&out, "grad.x").1,
            &dx,
            1e-6,
            1e-5,
        );
    }
    // The forward alone defaults to the mean, as PyTorch.
    let out = run_files("loss_mean", &["loss"], &inputs, None).unwrap();
    let want = loss::pointwise_loss("mse", &x, &t, 0.0, "mean")[0] as f32;
    common::assert_close("mse mean", &f32_of(&out, "loss").1, &[want], 1e-6, 1e-5);
    let err = run_files(
        "loss_bad",
        &["loss", "--attr", "reduction=avg"],
        &inputs,
        None,
    )
    .unwrap_err();
    assert!(err.contains("reduction=\"avg\""), "{err}");

    // cross_entropy, reduction none, with a mask.
    let logits = common::rand_vec(12, 54);
    let labels = vec![0u32, 3, 1];
    let mask = vec![1.0f32, 0.0, 1.0];
    let up = common::rand_vec(3, 55);
    let out = run_files(
        "ce_none",
        &["cross_entropy", "--attr", "reduction=none"],
        &[
            ("logits", f32t(&[3, 4], logits.clone())),
            ("labels", u32t(&[3], labels.clone())),
            ("mask", f32t(&[3], mask.clone())),
        ],
        Some(&[("loss", f32t(&[3], up.clone()))]),
    )
    .unwrap();
    let want: Vec<f32> = loss::cross_entropy_loss(&logits, 4, &labels, &mask, "none")
        .iter()
        .map(|&v| v as f32)
        .collect();
    common::assert_close("ce none", &f32_of(&out, "loss").1, &want, 1e-6, 1e-5);
    let dl = loss::cross_entropy_loss_grad(&logits, 4, &labels, &mask, "none", &up);
    common::assert_close(
        "ce grad.logits",
        &f32_of(&out, "grad.logits").1,
        &dl,
        1e-6,
        1e-5,
    );
}

#[test]
fn gelu_erf_gumbel_noise_softmax_axis_and_vq_backward_through_files() {
    use latentact_reference::{elementwise, gumbel, softmax_backward, vq};
    // Exact GELU.
    let x = common::rand_vec(9, 61)
        .iter()
        .map(|v| 4.0 * v)
        .collect::<Vec<_>>();
    let g = common::rand_vec(9, 62);
    let out = run_files(
        "gelu_erf",
        &["unary", "--op", "gelu_erf"],
        &[("x", f32t(&[9], x.clone()))],
        Some(&[("y", f32t(&[9], g.clone()))]),
    )
    .unwrap();
    common::assert_close(
        "gelu_erf",
        &f32_of(&out, "y").1,
        &elementwise::unary(&x, "gelu_erf", 0.0),
        1e-6,
        2e-6,
    );
    let dx = elementwise::unary_backward(&x, &g, "gelu_erf", 0.0);
    common::assert_close(
        "gelu_erf grad.x",
        &f32_of(&out, "grad.x").1,
        &dx,
        1e-6,
        2e-6,
    );

    // gumbel_softmax with uniforms given.
    let (n, k) = (3usize, 5usize);
    let logits = common::rand_vec(n * k, 63);
    let u: Vec<f32> = common::rand_vec(n * k, 64)
        .iter()
        .map(|v| 0.5 * (v + 1.0) + 1e-3)
        .collect();
    let gn = gumbel::gumbel_from_uniform(&u);
    let dy = common::rand_vec(n * k, 65);
    let inputs = [
        ("logits", f32t(&[n, k], logits.clone())),
        ("uniform", f32t(&[n, k], u.clone())),
    ];
    let out = run_files(
        "gumbel_u",
        &["gumbel_softmax", "--tau", "0.5"],
        &inputs,
        Some(&[("y", f32t(&[n, k], dy.clone()))]),
    )
    .unwrap();
    let want = gumbel::gumbel_softmax_given(&logits, n, k, &gn, 0.5, false);
    common::assert_close("gumbel y", &f32_of(&out, "y").1, &want, 2e-6, 1e-4);
    let want = gumbel::gumbel_softmax_given_backward(&logits, n, k, &gn, 0.5, &dy);
    common::assert_close(
        "gumbel grad.logits",
        &f32_of(&out, "grad.logits").1,
        &want,
        2e-6,
        1e-4,
    );
    assert!(!out.contains_key("grad.uniform"), "the noise is a constant");
    let err = run_files(
        "gumbel_bad",
        &["gumbel_softmax", "--seed", "3"],
        &inputs,
        None,
    )
    .unwrap_err();
    assert!(err.contains("seed"), "{err}");

    // softmax along axis 0 (= -2) of [3, 4].
    let xs = common::rand_vec(12, 66);
    let gy = common::rand_vec(12, 67);
    let out = run_files(
        "softmax_ax",
        &["softmax", "--axis", "-2"],
        &[("x", f32t(&[3, 4], xs.clone()))],
        Some(&[("y", f32t(&[3, 4], gy.clone()))]),
    )
    .unwrap();
    // The reference works on rows: transpose to [4, 3] and back.
    let tr = |v: &[f32], r: usize, c: usize| -> Vec<f32> {
        (0..r * c).map(|i| v[(i % r) * c + i / r]).collect()
    };
    let want = tr(
        &latentact_reference::softmax::softmax(&tr(&xs, 3, 4), 3),
        4,
        3,
    );
    common::assert_close("softmax axis -2", &f32_of(&out, "y").1, &want, 1e-6, 1e-5);
    let want = tr(
        &softmax_backward::backward(&tr(&xs, 3, 4), &tr(&gy, 3, 4), 3, false),
        4,
        3,
    );
    common::assert_close(
        "softmax axis -2 grad.x",
        &f32_of(&out, "grad.x").1,
        &want,
        1e-6,
        1e-5,
    );

    // vq_nearest: the distances are differentiable in x and the codebook.
    let (n, kc, d) = (4usize, 3usize, 5usize);
    let xv = common::rand_vec(n * d, 68);
    let cb = common::rand_vec(kc * d, 69);
    let gd = common::rand_vec(n * kc, 70);
    let out = run_files(
        "vq_bw",
        &["vq_nearest"],
        &[
            ("x", f32t(&[n, d], xv.clone())),
            ("codebook", f32t(&[kc, d], cb.clone())),
        ],
        Some(&[("distances", f32t(&[n, kc], gd.clone()))]),
    )
    .unwrap();
    let (want_dx, want_dc) = vq::sq_distances_backward(&xv, n, d, &cb, kc, &gd);
    common::assert_close("vq grad.x", &f32_of(&out, "grad.x").1, &want_dx, 1e-5, 1e-4);
    common::assert_close(
        "vq grad.codebook",
        &f32_of(&out, "grad.codebook").1,
        &want_dc,
        1e-5,
        1e-4,
    );
}

/// q_sample and sampler_step are linear in their float inputs, so each
/// input's gradient is the output gradient times that input's coefficient,
/// which the reference gives as its output for a unit input with the others
/// zero. Noise is given in another shape than x0 (only its size must match),
/// so its gradient comes back in its own shape; a timestep past the table is
/// clamped as in the forward.
#[test]
fn diffusion_backward_through_files_matches_the_reference() {
    use latentact::diffusion::NoiseSchedule;
    use latentact_reference::diffusion as reference;
    let schedule = NoiseSchedule::cosine(1000).unwrap();
    let ab = &schedule.alphas_cumprod;
    let (shape, n) = ([3usize, 2, 5], 30usize);
    let x0 = common::rand_vec(n, 41);
    let eps = common::rand_vec(n, 42);
    let g = common::rand_vec(n, 43);
    let t = vec![0u32, 500, 5000];
    let clamped = [0u32, 500, 999];
    let (zeros, ones) = (vec![0.0f32; n], vec![1.0f32; n]);
    let times =
        |a: &[f32], b: &[f32]| -> Vec<f32> { a.iter().zip(b).map(|(x, y)| x * y).collect() };

    // q_sample: d x_t / d x0 = sqrt(ab_t), d x_t / d eps = sqrt(1 - ab_t), per row.
    let out = run_files(
        "qs_bwd",
        &["q_sample"],
        &[
            ("x0", f32t(&shape, x0.clone())),
            ("t", u32t(&[3], t)),
            ("noise", f32t(&[n], eps.clone())),
        ],
        Some(&[("x_t", f32t(&shape, g.clone()))]),
    )
    .unwrap();
    let ref_q = |x: &[f32], e: &[f32]| {
        let e: Vec<f64> = e.iter().map(|&v| v as f64).collect();
        reference::q_sample(x, &clamped, ab, &e, n / 3)
    };
    let (s, v) = f32_of(&out, "x_t");
    assert_eq!(s, shape);
    common::assert_close("q_sample x_t", &v, &ref_q(&x0, &eps), 2e-6, 1e-5);
    let (s, v) = f32_of(&out, "grad.x0");
    assert_eq!(s, shape);
    common::assert_close(
        "q_sample grad.x0",
        &v,
        &times(&g, &ref_q(&ones, &zeros)),
        1e-6,
        1e-5,
    );
    let (s, v) = f32_of(&out, "grad.noise");
    assert_eq!(s, vec![n]);
    common::assert_close(
        "q_sample grad.noise",
        &v,
        &times(&g, &ref_q(&zeros, &ones)),
        1e-6,
        1e-5,
    );

    // sampler_step with guidance and given noise, at DDPM step 500's coefficients.
    let step = 500;
    let c = schedule.ddpm_coefs(step);
    let guidance = 2.5f32;
    let (x_t, uncond) = (common::rand_vec(n, 44), common::rand_vec(n, 45));
    let attrs = [
        format!("c_x0={}", c.c_x0),
        format!("c_xt={}", c.c_xt),
        format!("sigma={}", c.sigma),
        format!("guidance={guidance}"),
    ];
    let mut args = vec!["sampler_step"];
    for a in &attrs {
        args.extend(["--attr", a.as_str()]);
    }
    let out = run_files(
        "ss_bwd",
        &args,
        &[
            ("x_t", f32t(&shape, x_t.clone())),
            ("x0", f32t(&shape, x0.clone())),
            ("x0_uncond", f32t(&shape, uncond.clone())),
            ("noise", f32t(&[n], eps.clone())),
        ],
        Some(&[("x_prev", f32t(&shape, g.clone()))]),
    )
    .unwrap();
    let ref_step = |xt: &[f32], cond: &[f32], un: &[f32], z: &[f32]| {
        let z: Vec<f64> = z.iter().map(|&v| v as f64).collect();
        reference::ddpm_step(
            xt,
            &reference::guided(cond, un, guidance as f64),
            ab,
            step,
            &z,
        )
    };
    let (_, v) = f32_of(&out, "x_prev");
    common::assert_close(
        "sampler_step x_prev",
        &v,
        &ref_step(&x_t, &x0, &uncond, &eps),
        2e-6,
        1e-5,
    );
    for (name, unit) in [
        ("grad.x_t", ref_step(&ones, &zeros, &zeros, &zeros)),
        ("grad.x0", ref_step(&zeros, &ones, &zeros, &zeros)),
        ("grad.x0_uncond", ref_step(&zeros, &zeros, &ones, &zeros)),
        ("grad.noise", ref_step(&zeros, &zeros, &zeros, &ones)),
    ] {
        let (s, v) = f32_of(&out, name);
        let want_shape = if name == "grad.noise" {
            vec![n]
        } else {
            shape.to_vec()
        };
        assert_eq!(s, want_shape, "{name}");
        common::assert_close(
            &format!("sampler_step {name}"),
            &v,
            &times(&g, &unit),
            1e-6,
            1e-5,
        );
    }
    // The unguided step has no uncond input, and x0's weight is c_x0 alone.
    let out = run_files(
        "ss_bwd_plain",
        &["sampler_step", "--attr", &attrs[0], "--attr", &attrs[1]],
        &[("x_t", f32t(&shape, x_t)), ("x0", f32t(&shape, x0))],
        Some(&[("x_prev", f32t(&shape, g.clone()))]),
    )
    .unwrap();
    assert!(!out.contains_key("grad.x0_uncond"));
    let (_, v) = f32_of(&out, "grad.x0");
    let want: Vec<f32> = g.iter().map(|&x| x * c.c_x0).collect();
    common::assert_close("unguided grad.x0", &v, &want, 1e-6, 1e-6);
}

/// torch.take_along_dim broadcasts x and index against each other off the
/// axis: here x [2, 1, 5] against index [1, 3, 4] along axis -1, so both
/// are tiled to [2, 3, *] and x's gradient sums over its broadcast axis.
/// Shapes that do not broadcast, and ranks that differ, are errors.
#[test]
fn take_along_dim_broadcasts_forward_and_backward_through_files() {
    use latentact_reference::{shape, shape_backward};
    let (xs, is) = ([2usize, 1, 5], [1usize, 3, 4]);
    let x = common::rand_vec(10, 51);
    let idx = vec![4u32, 0, 0, 2, 1, 3, 4, 4, 0, 1, 2, 3];
    let ys = shape::take_along_dim_shape(&xs, 2, &is);
    assert_eq!(ys, [2, 3, 4]);
    let y = shape::take_along_dim(&x, &xs, 2, &idx, &is);
    let g = common::rand_vec(24, 52);
    let out = run_files(
        "take_along",
        &["take_along_dim", "--axis", "-1"],
        &[
            ("x", f32t(&xs, x.clone())),
            ("index", u32t(&is, idx.clone())),
        ],
        Some(&[("y", f32t(&ys, g.clone()))]),
    )
    .unwrap();
    assert_eq!(f32_of(&out, "y"), (ys.clone(), y));
    let want = shape_backward::take_along_dim_backward(&g, &xs, 2, &idx, &is);
    let (gs, gx) = f32_of(&out, "grad.x");
    assert_eq!(gs, xs);
    common::assert_close("take_along_dim grad.x", &gx, &want, 1e-6, 1e-6);
    // Without broadcasting it is torch.gather.
    let same = shape::gather_elements(&x, &[2, 5], 1, &[1, 4, 0, 3], &[2, 2]);
    let out = run_files(
        "take_along_plain",
        &["take_along_dim", "--axis", "1"],
        &[
            ("x", f32t(&[2, 5], x.clone())),
            ("index", u32t(&[2, 2], vec![1, 4, 0, 3])),
        ],
        None,
    )
    .unwrap();
    assert_eq!(f32_of(&out, "y").1, same);
    for (tag, ishape, data, needle) in [
        (
            "take_along_bad_bc",
            vec![3usize, 2, 1],
            vec![0u32; 6],
            "do not broadcast on axis 0",
        ),
        (
            "take_along_bad_rank",
            vec![4usize],
            vec![0u32; 4],
            "must have the rank of x",
        ),
        (
            "take_along_bad_idx",
            vec![1usize, 1, 1],
            vec![5u32],
            "index 5",
        ),
    ] {
        let err = run_files(
            tag,
            &["take_along_dim", "--axis", "-1"],
            &[("x", f32t(&xs, x.clone())), ("index", u32t(&ishape, data))],
            None,
        )
        .unwrap_err();
        assert!(err.contains(needle), "{tag}: {err}");
    }
}
