//! `latentact data contacts`: the data engine (paper §3.4) on one clip file.
//!
//! Input tensors (safetensors):
//!
//! | name          | shape     | dtype   | meaning                                      |
//! |---------------|-----------|---------|----------------------------------------------|
//! | `mano`        | [T, 61]   | float   | pose 48 + betas 10 + trans 3 (or the three below) |
//! | `pose`        | [T, 48]   | float   | axis-angle, camera frame                     |
//! | `betas`       | [T, 10]   | float   | optional (zeros)                             |
//! | `trans`       | [T, 3]    | float   | optional (zeros), metres, camera frame       |
//! | `intrinsics`  | [4] / [6] | float   | fx, fy, cx, cy (, width, height = W, H)      |
//! | `object_mask` | [T, H, W] | integer | nonzero = object                             |
//!
//! Output tensors: `contacts` [T, 778] u8, `contact_points` [T, 3] f32 (zeros
//! where there is no contact), `has_contact` [T] u8.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::{Args, Subcommand};
use safetensors::Dtype;

use crate::data::engine::{split_mano_params, ClipInput, DataEngine, EngineConfig, MANO_PARAMS};
use crate::mano::load_or_procedural;
use crate::ops::lbs::{NUM_BETAS, NUM_VERTS, POSE_DIM};
use crate::render::Intrinsics;
use crate::runtime::Context;
use crate::tensor_io::{read_safetensors, write_atomic, HostTensor};

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Label one clip: per-vertex contacts, contact points and a has-contact flag per frame from
    /// MANO parameters, camera intrinsics and object masks (the data engine, paper §3.4).
    Contacts(ContactsArgs),
    /// Synthesise a dataset of the synthetic interaction world (SPEC §5): MANO hand clips with
    /// data-engine contacts, frozen image/text features and the four generalisation splits.
    Synth(SynthArgs),
    /// Summarise a dataset: clips per split, per action and per object; render clips to PNG.
    Inspect(InspectArgs),
}

#[derive(Args, Debug)]
pub struct ContactsArgs {
    /// The clip: `mano` [T,61] or `pose` [T,48] (+ optional `betas` [T,10], `trans` [T,3]),
    /// `intrinsics` [4] (fx, fy, cx, cy) or [6] (+ width, height), `object_mask` [T,H,W] integers.
    #[arg(long, value_name = "IN.safetensors")]
    clip: PathBuf,
    /// Where to write `contacts` [T,778] u8, `contact_points` [T,3] f32 and `has_contact` [T] u8
    /// (written atomically).
    #[arg(long, value_name = "OUT.safetensors")]
    out: PathBuf,
    /// Seed of the per-frame boundary-jitter radii.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Smallest object-mask dilation radius (pixels), 0..=256.
    #[arg(long, default_value_t = EngineConfig::default().jitter_min, value_parser = super::limits::jitter)]
    jitter_min: u32,
    /// Largest object-mask dilation radius (pixels), 0..=256.
    #[arg(long, default_value_t = EngineConfig::default().jitter_max, value_parser = super::limits::jitter)]
    jitter_max: u32,
    /// Depth tolerance of vertex visibility (metres), in [0, 1].
    #[arg(long, default_value_t = EngineConfig::default().visibility_eps, value_parser = super::limits::visibility_eps)]
    visibility_eps: f32,
    /// A MANO asset; default: the bundled procedural hand.
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
}

pub use super::data_synth::{InspectArgs, SynthArgs};

pub fn run(cmd: DataCommand) -> anyhow::Result<()> {
    match cmd {
        DataCommand::Contacts(args) => contacts(&args),
        DataCommand::Synth(args) => super::data_synth::synth(&args),
        DataCommand::Inspect(args) => super::data_synth::inspect(&args),
    }
}

fn contacts(args: &ContactsArgs) -> anyhow::Result<()> {
    let inputs = read_safetensors(&args.clip)?;
    let src = args.clip.display().to_string();
    let (pose, betas, trans) = match inputs.get("mano") {
        Some(_) => {
            for other in ["pose", "betas", "trans"] {
                if inputs.contains_key(other) {
                    bail!(
                        "{src}: has both \"mano\" [T, {MANO_PARAMS}] and {other:?}; give one form"
                    );
                }
            }
            split_mano_params(&floats(&inputs, &src, "mano", MANO_PARAMS, None)?)?
        }
        None => {
            let pose = floats(&inputs, &src, "pose", POSE_DIM, None)?;
            let t = pose.len() / POSE_DIM;
            let betas = floats(&inputs, &src, "betas", NUM_BETAS, Some(t))?;
            let trans = floats(&inputs, &src, "trans", 3, Some(t))?;
            (pose, betas, trans)
        }
    };
    let t = pose.len() / POSE_DIM;

    let Some(mask) = inputs.get("object_mask") else {
        bail!(
            "{src}: missing tensor \"object_mask\" [T, H, W] (the file has {:?})",
            inputs.keys().collect::<Vec<_>>()
        );
    };
    let HostTensor::U32 { shape, data } = mask else {
        bail!("{src}: tensor \"object_mask\" must be integers (u8/bool) [T, H, W], got floats");
    };
    if shape.len() != 3 || shape[0] != t || shape[1] == 0 || shape[2] == 0 {
        bail!("{src}: tensor \"object_mask\" has shape {shape:?}; expected [{t}, H, W] (T from the MANO parameters)");
    }
    let (h, w) = (shape[1], shape[2]);
    let mask: Vec<u8> = data.iter().map(|&v| (v != 0) as u8).collect();

    let Some(k) = inputs.get("intrinsics") else {
        bail!("{src}: missing tensor \"intrinsics\" [4] (fx, fy, cx, cy) or [6] (+ width, height)");
    };
    let HostTensor::F32 { shape, data: k } = k else {
        bail!("{src}: tensor \"intrinsics\" must be floats [4] or [6], got integers");
    };
    if !(shape == &[4] || shape == &[6]) {
        bail!("{src}: tensor \"intrinsics\" has shape {shape:?}; expected [4] (fx, fy, cx, cy) or [6] (+ width, height)");
    }
    if k.len() == 6 && (k[4] != w as f32 || k[5] != h as f32) {
        bail!(
            "{src}: intrinsics give a {}x{} image but \"object_mask\" is {w}x{h} (W x H)",
            k[4],
            k[5]
        );
    }
    let intrinsics = Intrinsics {
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
        width: w as u32,
        height: h as u32,
    };

    let config = EngineConfig {
        jitter_min: args.jitter_min,
        jitter_max: args.jitter_max,
        seed: args.seed,
        visibility_eps: args.visibility_eps,
    };
    let asset = load_or_procedural(args.mano.as_deref())?;
    let ctx = Context::new()?;
    let engine = DataEngine::new(&ctx, &asset)?;
    let start = std::time::Instant::now();
    let clip = ClipInput {
        pose: &pose,
        betas: &betas,
        trans: &trans,
        intrinsics,
        object_mask: &mask,
    };
    let out = engine
        .contacts(&clip, &config)
        .with_context(|| format!("labelling {src}"))?;
    let secs = start.elapsed().as_secs_f64();

    let points: &[u8] = bytemuck::cast_slice(&out.contact_points);
    write_u8_f32(
        &args.out,
        &[
            ("contacts", Dtype::U8, vec![t, NUM_VERTS], &out.contacts),
            ("contact_points", Dtype::F32, vec![t, 3], points),
            ("has_contact", Dtype::U8, vec![t], &out.has_contact),
        ],
    )?;
    let frames_with = out.has_contact.iter().filter(|&&c| c != 0).count();
    let labels = out.contacts.iter().filter(|&&c| c != 0).count();
    eprintln!(
        "labelled {t} frames ({w}x{h}) in {secs:.2} s: {frames_with} with contact, {labels} \
         contact labels; wrote {}",
        args.out.display()
    );
    Ok(())
}

/// A float input [T, width]; absent optional inputs are zeros of `rows` rows.
fn floats(
    inputs: &BTreeMap<String, HostTensor>,
    src: &str,
    name: &str,
    width: usize,
    rows: Option<usize>,
) -> anyhow::Result<Vec<f32>> {
    let Some(t) = inputs.get(name) else {
        return match rows {
            Some(n) => Ok(vec![0.0; n * width]),
            None => bail!(
                "{src}: missing tensor {name:?} [T, {width}] (give \"mano\" [T, {MANO_PARAMS}] or \
                 \"pose\" [T, {POSE_DIM}]; the file has {:?})",
                inputs.keys().collect::<Vec<_>>()
            ),
        };
    };
    let HostTensor::F32 { shape, data } = t else {
        bail!("{src}: tensor {name:?} must be floats [T, {width}], got integers");
    };
    let ok = shape.len() == 2 && shape[1] == width && rows.is_none_or(|n| shape[0] == n);
    if !ok {
        let want = rows.map_or("T".to_string(), |n| n.to_string());
        bail!("{src}: tensor {name:?} has shape {shape:?}; expected [{want}, {width}]");
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        bail!("{src}: tensor {name:?} has a non-finite value at flat index {i}");
    }
    Ok(data.clone())
}

/// Writes raw little-endian tensors (u8 and f32 here), atomically.
fn write_u8_f32(path: &Path, tensors: &[(&str, Dtype, Vec<usize>, &[u8])]) -> anyhow::Result<()> {
    let views = tensors
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            let view = safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes)
                .map_err(|e| anyhow::anyhow!("tensor {name:?}: {e}"))?;
            Ok((name.to_string(), view))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, None).context("serialising safetensors")?;
    write_atomic(path, &bytes)
}
