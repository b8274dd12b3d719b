//! Writes what the browser build (`web/`) checks itself against: kernel
//! cases with their native outputs, a trained LatentAct's checkpoints, a few
//! clips, and the native prediction (trajectory, contact logits, skinned
//! vertices) of those clips.
//!
//! cargo run --release --example web_assets -- DATA RUN OUT [CLIPS] [PRESET]
//!
//! DATA is a dataset directory, RUN a folder with intercode/, indexer/ and
//! interpred/best.safetensors (as `latentact demo` or `train` leave them),
//! OUT the folder the page serves as assets/ (web/build.sh uses
//! web/www/assets). CLIPS (default 2) clips are taken from the start of the
//! task split's test part; PRESET defaults to tiny.
//!
//! OUT gets: kernels.json (one entry per case: name, op, attrs, atol, rtol),
//! kernels/NAME.in.safetensors and NAME.out.safetensors, wgsl.json and
//! wgsl/*.wgsl (every kernel, includes expanded), model/*.safetensors,
//! clips.safetensors, native.safetensors and meta.json.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use latentact::data::{splits::SplitKind, Dataset};
use latentact::model::registry::{latentact_from_bytes, LatentActBytes};
use latentact::model::trajectory::{skin_with_procedural_hand, DIM};
use latentact::model::{Conditioning, Preset, Setting, Variant};
use latentact::nn::HostRng;
use latentact::ops::registry::{Attrs, Inputs};
use latentact::tensor_io::{write_atomic, write_safetensors, HostTensor};
use latentact::Context;

#[allow(dead_code)] // tests/model_pipeline.rs includes this file and calls `run`
fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 || args.iter().any(|a| a == "-h" || a == "--help") {
        eprintln!("usage: web_assets DATA RUN OUT [CLIPS] [PRESET]");
        return ExitCode::from(2);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("web_assets: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// One kernel case: op, attributes, inputs (name, shape; random normal or
/// zeros), and the tolerance the browser must meet.
struct Case {
    name: &'static str,
    op: &'static str,
    attrs: &'static [&'static str],
    inputs: &'static [(&'static str, &'static [usize])],
    /// Inputs that are all zeros instead.
    zeros: &'static [&'static str],
    atol: f32,
    rtol: f32,
}

/// Awkward shapes (nothing a multiple of a tile), every family the models
/// use, and no op whose `kernel run` reads its inputs back to the host (a
/// page cannot wait for that).
const CASES: &[Case] = &[
    Case {
        name: "matmul_bias_gelu",
        op: "matmul",
        attrs: &["activation=gelu"],
        inputs: &[("a", &[3, 37, 53]), ("b", &[53, 29]), ("bias", &[29])],
        zeros: &[],
        atol: 1e-4,
        rtol: 1e-4,
    },
    Case {
        name: "matmul_trans_b",
        op: "matmul",
        attrs: &["trans_b=true"],
        inputs: &[("a", &[45, 64]), ("b", &[33, 64])],
        zeros: &[],
        atol: 1e-4,
        rtol: 1e-4,
    },
    Case {
        name: "matmul_naive",
        op: "matmul",
        attrs: &["variant=naive", "trans_a=true"],
        inputs: &[("a", &[19, 17]), ("b", &[19, 23])],
        zeros: &[],
        atol: 1e-4,
        rtol: 1e-4,
    },
    Case {
        name: "attention",
        op: "attention",
        attrs: &[],
        inputs: &[
            ("q", &[2, 3, 30, 16]),
            ("k", &[2, 3, 30, 16]),
            ("v", &[2, 3, 30, 16]),
        ],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-4,
    },
    Case {
        name: "softmax",
        op: "softmax",
        attrs: &[],
        inputs: &[("x", &[7, 131])],
        zeros: &[],
        atol: 1e-6,
        rtol: 1e-4,
    },
    Case {
        name: "log_softmax",
        op: "log_softmax",
        attrs: &[],
        inputs: &[("x", &[5, 97])],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-5,
    },
    Case {
        name: "layer_norm",
        op: "layer_norm",
        attrs: &[],
        inputs: &[("x", &[9, 70]), ("weight", &[70]), ("bias", &[70])],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-4,
    },
    Case {
        name: "gelu",
        op: "unary",
        attrs: &["op=gelu"],
        inputs: &[("x", &[1001])],
        zeros: &[],
        atol: 1e-6,
        rtol: 1e-5,
    },
    Case {
        name: "sigmoid",
        op: "unary",
        attrs: &["op=sigmoid"],
        inputs: &[("x", &[333])],
        zeros: &[],
        atol: 1e-6,
        rtol: 1e-5,
    },
    Case {
        name: "broadcast_mul",
        op: "binary",
        attrs: &["op=mul"],
        inputs: &[("a", &[4, 1, 5]), ("b", &[3, 5])],
        zeros: &[],
        atol: 0.0,
        rtol: 1e-6,
    },
    Case {
        name: "sum_axis1",
        op: "sum",
        attrs: &["axis=1"],
        inputs: &[("x", &[6, 77, 5])],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-5,
    },
    Case {
        name: "max_last",
        op: "max",
        attrs: &[],
        inputs: &[("x", &[13, 41])],
        zeros: &[],
        atol: 0.0,
        rtol: 0.0,
    },
    Case {
        name: "conv3d",
        op: "conv3d",
        attrs: &["padding=1", "relu=true"],
        inputs: &[
            ("x", &[2, 3, 7, 6, 5]),
            ("weight", &[4, 3, 3, 3, 3]),
            ("bias", &[4]),
        ],
        zeros: &[],
        atol: 1e-4,
        rtol: 1e-4,
    },
    Case {
        name: "maxpool3d",
        op: "maxpool3d",
        attrs: &[],
        inputs: &[("x", &[2, 3, 8, 6, 4])],
        zeros: &[],
        atol: 0.0,
        rtol: 0.0,
    },
    Case {
        name: "vq_nearest",
        op: "vq_nearest",
        attrs: &[],
        inputs: &[("x", &[50, 16]), ("codebook", &[37, 16])],
        zeros: &[],
        atol: 1e-4,
        rtol: 1e-4,
    },
    Case {
        name: "permute",
        op: "permute",
        attrs: &["perm=2,0,1"],
        inputs: &[("x", &[3, 4, 5])],
        zeros: &[],
        atol: 0.0,
        rtol: 0.0,
    },
    Case {
        // The rest hand, moved: vertices = template + trans for every item.
        name: "mano_lbs_rest",
        op: "mano_lbs",
        attrs: &[],
        inputs: &[("pose", &[5, 48]), ("betas", &[5, 10]), ("trans", &[5, 3])],
        zeros: &["pose", "betas"],
        atol: 1e-5,
        rtol: 1e-4,
    },
    Case {
        name: "mano_lbs",
        op: "mano_lbs",
        attrs: &[],
        inputs: &[("pose", &[5, 48]), ("betas", &[5, 10]), ("trans", &[5, 3])],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-4,
    },
    Case {
        name: "gumbel_softmax",
        op: "gumbel_softmax",
        attrs: &["tau=0.5", "seed=3", "offset=7"],
        inputs: &[("logits", &[6, 11])],
        zeros: &[],
        atol: 1e-5,
        rtol: 1e-4,
    },
    // Diffusion's noise and fused sampler step (guided, noise from the
    // RNG). WGSL lets cos err by 2^-11 absolute on [-π, π], and Box–Muller
    // scales that by the radius √(−2 ln u) ≤ 5.8 for f32 u: 3e-3 on z,
    // σ = 0.2 of it in the step (SwiftShader measured 5.6e-4 and 1.1e-4).
    Case {
        name: "normal",
        op: "normal",
        attrs: &["shape=5,67", "seed=3", "offset=7"],
        inputs: &[],
        zeros: &[],
        atol: 3e-3,
        rtol: 0.0,
    },
    Case {
        name: "sampler_step",
        op: "sampler_step",
        attrs: &[
            "c_x0=0.3",
            "c_xt=0.9",
            "sigma=0.2",
            "guidance=2.5",
            "seed=3",
            "offset=7",
        ],
        inputs: &[("x_t", &[5, 67]), ("x0", &[5, 67]), ("x0_uncond", &[5, 67])],
        zeros: &[],
        atol: 6e-4,
        rtol: 1e-4,
    },
];

/// Writes the assets; `args` as on the command line (DATA RUN OUT [CLIPS] [PRESET]).
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let (data_dir, run_dir, out) = (
        PathBuf::from(&args[0]),
        PathBuf::from(&args[1]),
        PathBuf::from(&args[2]),
    );
    let clips: usize = match args.get(3) {
        Some(s) => s
            .parse()
            .with_context(|| format!("CLIPS {s:?} is not a number"))?,
        None => 2,
    };
    let preset_name = args.get(4).map(String::as_str).unwrap_or("tiny");
    let ctx = if std::env::var("WEB_ASSETS_GPU_KIND").is_ok() {
        Context::with_options(latentact::ContextOptions {
            kind: Some(latentact::runtime::AdapterKind::Gpu),
            ..latentact::ContextOptions::from_env()?
        })?
    } else {
        Context::new()?
    };
    write_kernel_cases(&ctx, &out)?;
    write_kernel_sources(&out)?;
    write_prediction(&ctx, &data_dir, &run_dir, &out, clips, preset_name)?;
    eprintln!("web_assets: wrote {}", out.display());
    Ok(())
}

fn write_kernel_cases(ctx: &std::sync::Arc<Context>, out: &Path) -> anyhow::Result<()> {
    let mut rng = HostRng::new(0x3eb);
    let mut entries = Vec::new();
    for case in CASES {
        let mut host = BTreeMap::new();
        for &(name, shape) in case.inputs {
            let n = shape.iter().product();
            // Hand-sized values for MANO (radians, betas, metres); N(0, 1) else.
            let std = if case.op == "mano_lbs" { 0.3 } else { 1.0 };
            host.insert(
                name.to_string(),
                HostTensor::F32 {
                    shape: shape.to_vec(),
                    data: if case.zeros.contains(&name) {
                        vec![0.0; n]
                    } else {
                        rng.normal_vec(n, std)
                    },
                },
            );
        }
        let pairs: Vec<String> = case.attrs.iter().map(|s| s.to_string()).collect();
        let attrs = Attrs::parse(&pairs).map_err(|e| anyhow::anyhow!(e))?;
        let mut tensors = BTreeMap::new();
        for (name, t) in &host {
            tensors.insert(name.clone(), t.to_device(ctx)?);
        }
        let inputs = Inputs {
            ctx: ctx.clone(),
            tensors,
        };
        // As the page finds it (web/src/lib.rs).
        let op =
            latentact::mano::find_op(case.op).with_context(|| format!("no op {:?}", case.op))?;
        let outputs = (op.run)(&inputs, &attrs).with_context(|| format!("case {}", case.name))?;
        let mut host_out = BTreeMap::new();
        for (name, t) in outputs {
            host_out.insert(name, HostTensor::from_device(&t)?);
        }
        let dir = out.join("kernels");
        write_safetensors(&dir.join(format!("{}.in.safetensors", case.name)), &host)?;
        write_safetensors(
            &dir.join(format!("{}.out.safetensors", case.name)),
            &host_out,
        )?;
        let attrs_json: Vec<String> = case.attrs.iter().map(|a| format!("{a:?}")).collect();
        entries.push(format!(
            "  {{\"name\": {:?}, \"op\": {:?}, \"attrs\": [{}], \"atol\": {:e}, \"rtol\": {:e}}}",
            case.name,
            case.op,
            attrs_json.join(", "),
            case.atol,
            case.rtol
        ));
    }
    write_atomic(
        &out.join("kernels.json"),
        format!("[\n{}\n]\n", entries.join(",\n")).as_bytes(),
    )
}

/// Every kernel of `kernels/` with its includes expanded, as the runtime
/// hands it to the device, for the self-check page to compile: the browser's
/// WGSL compiler is stricter than naga in places (uniformity, literals).
fn write_kernel_sources(out: &Path) -> anyhow::Result<()> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "wgsl") {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let source = std::fs::read_to_string(&path)?;
            let expanded = latentact::runtime::wgsl::expand(&name, &source)?;
            write_atomic(&out.join("wgsl").join(&name), expanded.as_bytes())?;
            names.push(format!("{name:?}"));
        }
    }
    names.sort();
    write_atomic(
        &out.join("wgsl.json"),
        format!("[{}]\n", names.join(", ")).as_bytes(),
    )
}

/// The task split's test clips (the clips the page predicts come from there).
pub fn test_clips(data: &Dataset) -> anyhow::Result<&[u32]> {
    Ok(data.split(SplitKind::Task)?.parts()[2].1)
}

fn write_prediction(
    ctx: &std::sync::Arc<Context>,
    data_dir: &Path,
    run_dir: &Path,
    out: &Path,
    clips: usize,
    preset_name: &str,
) -> anyhow::Result<()> {
    let data = Dataset::open(data_dir)?;
    let test = test_clips(&data)?;
    anyhow::ensure!(
        test.len() >= clips,
        "the task split's test part has {} clips, {clips} asked for",
        test.len()
    );
    let batch = data.batch(&test[..clips]);
    let mut preset = Preset::by_name(preset_name)?;
    preset.frames = data.frames();
    let mut bytes = BTreeMap::new();
    for stage in ["intercode", "indexer", "interpred"] {
        let path = run_dir.join(stage).join("best.safetensors");
        let b = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        write_atomic(&out.join("model").join(format!("{stage}.safetensors")), &b)?;
        bytes.insert(stage, (b, path));
    }
    let part = |s: &str| (&bytes[s].0[..], bytes[s].1.as_path());
    let mut model = latentact_from_bytes(
        ctx,
        &preset,
        data.dims(),
        LatentActBytes {
            intercode: part("intercode"),
            indexer: part("indexer"),
            interpred: part("interpred"),
        },
    )?;
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    let pred = model.predict_on_device(&batch, cond)?.read()?;
    // Skinned as the page skins them: the procedural MANO hand.
    let skinned = skin_with_procedural_hand(ctx, &pred.trajectory)?;
    let f32t = |shape: Vec<usize>, data: Vec<f32>| HostTensor::F32 { shape, data };
    let (b, t, v) = (clips, pred.frames, data.dims().vertices);
    let native = BTreeMap::from([
        (
            "trajectory".to_string(),
            f32t(vec![b, t, DIM], pred.trajectory.clone()),
        ),
        (
            "contact_logits".to_string(),
            f32t(vec![b, t, v], pred.contact_logits.clone()),
        ),
        (
            "vertices".to_string(),
            f32t(vec![b, t, v, 3], skinned.vertices.to_vec()?),
        ),
    ]);
    write_safetensors(&out.join("native.safetensors"), &native)?;
    write_atomic(&out.join("clips.safetensors"), &batch.to_safetensors()?)?;
    write_atomic(
        &out.join("meta.json"),
        format!(
            "{{\"preset\": {preset_name:?}, \"clips\": {clips}, \"frames\": {t}, \
             \"adapter\": {:?}}}\n",
            ctx.adapter_name()
        )
        .as_bytes(),
    )
}
