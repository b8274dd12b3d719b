//! `latentact predict`: one interaction trajectory from a dataset clip's
//! inputs or from feature files, with meshes, contacts and a Figure-6 picture.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::Args;

use crate::data::Dataset;
use crate::eval::figure_inputs::{caption, FigureInputs, InputImage};
use crate::eval::{check_prediction, parse_setting, parse_variant, HandSkinner};
use crate::model::registry::build_predictor;
use crate::model::{Conditioning, Preset};
use crate::pipeline::parse_method;
use crate::pipeline::predict::{
    single_clip_batch, text_features_for_action, write_prediction, GroundTruth,
};
use crate::render::Rasterizer;
use crate::runtime::Context;
use crate::tensor_io::{read_safetensors, HostTensor};

use super::eval::CheckpointArgs;

#[derive(Args, Debug)]
pub struct PredictArgs {
    /// The dataset the model was trained on (its feature sizes and T; with --clip, the
    /// clip's image features, action text features, contact point and ground truth).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// A clip of --data to predict (the ground truth is drawn beside the prediction).
    #[arg(long, value_name = "I")]
    clip: Option<u32>,
    /// Instead of --clip: image features, a safetensors file with `image_features` [768]
    /// (optionally `goal_features` for interp), or a single tensor.
    #[arg(long, value_name = "FILE.safetensors", conflicts_with = "clip")]
    image_features: Option<PathBuf>,
    /// Text features of the action: `text_features` [512] or a single tensor.
    #[arg(long, value_name = "FILE.safetensors", conflicts_with = "clip")]
    text_features: Option<PathBuf>,
    /// Action text, embedded with the synthetic world's fixed text embedding (e.g. "open the bottle").
    #[arg(long, conflicts_with_all = ["clip", "text_features"])]
    action: Option<String>,
    /// 3D contact point in the first-frame camera frame, metres: x,y,z.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    contact_point: Option<String>,
    /// Method: latentact, hctformer, hctdiff or latentact-diff.
    #[arg(long, default_value = "latentact")]
    method: String,
    /// Preset the checkpoints were trained with.
    #[arg(long, default_value = "small")]
    preset: String,
    #[command(flatten)]
    ckpts: CheckpointArgs,
    /// forecast or interp.
    #[arg(long, default_value = "forecast")]
    setting: String,
    /// hand or nohand image features (dataset clips only).
    #[arg(long, default_value = "hand")]
    variant: String,
    /// Gumbel-sample the codes (temperature 0.5) instead of argmax.
    #[arg(long)]
    stochastic: bool,
    /// Output folder: prediction.safetensors, meshes/frame_XX.<ext>, figure.png.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Mesh format: ply or obj (both with contact as vertex colour).
    #[arg(long, default_value = "ply", value_parser = ["ply", "obj"])]
    mesh_format: String,
    /// Pixels per view in figure.png, 16..=4096.
    #[arg(long, default_value_t = 192, value_parser = super::limits::image_size)]
    size: u32,
    /// MANO asset (default: the bundled procedural hand).
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
}

/// A float vector from a safetensors file: tensor `name`, or its only tensor.
fn read_vector(path: &Path, name: &str, len: usize) -> anyhow::Result<Vec<f32>> {
    let t = read_safetensors(path)?;
    let v = match t.get(name) {
        Some(v) => v,
        None if t.len() == 1 => t.values().next().unwrap(),
        None => bail!(
            "{}: no tensor {name:?} (and not a single-tensor file: {:?})",
            path.display(),
            t.keys().collect::<Vec<_>>()
        ),
    };
    let HostTensor::F32 { data, shape } = v else {
        bail!("{}: {name:?} must be a float tensor", path.display());
    };
    if data.len() != len {
        bail!(
            "{}: {name:?} has shape {shape:?}; expected {len} values",
            path.display()
        );
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        bail!(
            "{}: {name:?} has a non-finite value ({}) at index {i}",
            path.display(),
            data[i]
        );
    }
    Ok(data.clone())
}

fn parse_point(s: &str) -> anyhow::Result<[f32; 3]> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--contact-point {s:?}: expected x,y,z in metres"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([x, y, z]),
        _ => bail!("--contact-point {s:?}: expected three finite numbers x,y,z"),
    }
}

pub fn run(args: PredictArgs) -> anyhow::Result<()> {
    let mut preset = Preset::by_name(&args.preset)?;
    let data = Dataset::open(&args.data)?;
    preset.frames = data.frames();
    let (dims, frames) = (data.dims(), data.frames());
    let cond = Conditioning {
        setting: parse_setting(&args.setting)?,
        variant: parse_variant(&args.variant)?,
        stochastic: args.stochastic,
    };
    let batch = match (args.clip, &args.image_features) {
        (Some(c), _) => {
            if c as usize >= data.len() {
                bail!("--clip {c}: the dataset has {} clips", data.len());
            }
            data.batch(&[c])
        }
        (None, Some(img)) => {
            let image = read_vector(img, "image_features", dims.image)?;
            // The goal image is the interp setting's input: it must be there
            // (by name: a single-tensor file has none), well-formed, and is
            // checked whenever present.
            let has_goal = read_safetensors(img)?.contains_key("goal_features");
            let goal = if has_goal {
                Some(read_vector(img, "goal_features", dims.image)?)
            } else if cond.setting == crate::model::Setting::Interp {
                bail!(
                    "--setting interp needs the goal image's features: {} has no tensor \
                     \"goal_features\" [{}]",
                    img.display(),
                    dims.image
                );
            } else {
                None
            };
            let text = match (&args.text_features, &args.action) {
                (Some(f), _) => read_vector(f, "text_features", dims.text)?,
                (None, Some(a)) => text_features_for_action(a, dims)?,
                (None, None) => bail!("give --text-features FILE or --action TEXT"),
            };
            let Some(p) = &args.contact_point else {
                bail!("give --contact-point x,y,z with --image-features");
            };
            single_clip_batch(
                dims,
                frames,
                &image,
                goal.as_deref(),
                &text,
                parse_point(p)?,
            )?
        }
        (None, None) => bail!("give --clip I, or --image-features with --text-features/--action"),
    };
    let ctx = Context::new()?;
    let method = parse_method(&args.method)?;
    let mut predictor = build_predictor(
        &ctx,
        method,
        &preset,
        &data,
        &args.ckpts.resolve_for(&[method])?,
    )?;
    let pred = predictor.predict(&batch, cond)?;
    check_prediction(&pred, &batch, "predict")?;
    let asset = crate::mano::load_or_procedural(args.mano.as_deref())?;
    let skinner = HandSkinner::new(&ctx, &asset)?;
    let rasterizer = Rasterizer::new(&ctx)?;
    let gt = args.clip.map(|_| GroundTruth {
        trajectory: &batch.trajectory,
        contacts: &batch.contacts,
    });
    let inputs = if args.clip.is_some() {
        FigureInputs::from_clip(&data, &batch, cond, Some(method.name()))
    } else {
        // Feature files: the pictures come back only if the features are
        // the synthetic world's; the scene (so the camera) is unknown.
        let n = dims.image;
        FigureInputs {
            action: args.action.clone(),
            image: InputImage::from_features(&batch.image_features[..n], None),
            goal: (cond.setting == crate::model::Setting::Interp)
                .then(|| InputImage::from_features(&batch.goal_features[..n], None)),
            contact_point: Some([
                batch.contact_points[0],
                batch.contact_points[1],
                batch.contact_points[2],
            ]),
            caption: Some(caption(Some(method.name()), cond)),
        }
    };
    let files = write_prediction(
        &rasterizer,
        &skinner,
        &pred,
        0,
        gt,
        &inputs,
        &args.out,
        &args.mesh_format,
        args.size,
    )?;
    println!(
        "{} {} {}: wrote {}, {} meshes under {}, {}",
        method.name(),
        cond.setting.name(),
        cond.variant.name(),
        files.parameters.display(),
        files.meshes.len(),
        args.out.join("meshes").display(),
        files.figure.display()
    );
    Ok(())
}
