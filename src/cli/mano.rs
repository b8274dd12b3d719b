//! `latentact mano export|check|lbs`: the MANO asset on the command line.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};

use crate::mano::{load_or_procedural, ManoAsset};
use crate::ops::lbs::{keypoints21, MANO_FINGERTIPS, NUM_BETAS, NUM_JOINTS, NUM_VERTS, POSE_DIM};
use crate::runtime::{Context, Tensor};
use crate::tensor_io::{read_safetensors, write_safetensors, HostTensor};

#[derive(Subcommand, Debug)]
pub enum ManoCommand {
    /// Write the bundled procedural right hand as a MANO safetensors asset.
    Export(ExportArgs),
    /// Validate a MANO asset (e.g. one made by tools/mano_to_safetensors.py) and summarise it.
    Check(CheckArgs),
    /// Skin MANO parameters: pose [N,48], betas [N,10], trans [N,3] in; vertices [N,778,3],
    /// joints [N,16,3] and OpenPose keypoints21 [N,21,3] out (metres).
    Lbs(LbsArgs),
    /// Render the hand in named poses (flat, fist, pinch, point) to a PNG:
    /// one column per pose, the camera view above a side view.
    Render(RenderArgs),
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Poses to show, comma-separated.
    #[arg(long, default_value = "flat,fist,pinch,point")]
    poses: String,
    /// Output PNG (written atomically).
    #[arg(long, value_name = "OUT.png")]
    out: PathBuf,
    /// Image size of each view in pixels, 16..=4096.
    #[arg(long, default_value_t = 256, value_parser = super::limits::image_size)]
    size: u32,
    /// A MANO asset; default: the bundled procedural hand.
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Where to write the asset (safetensors, written atomically).
    #[arg(long, value_name = "MANO.safetensors")]
    out: PathBuf,
}

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// The asset to check.
    path: PathBuf,
}

#[derive(Args, Debug)]
pub struct LbsArgs {
    /// Input tensors: `pose` [N,48] axis-angle (3 global + 15 joints × 3, flat-hand mean);
    /// optional `betas` [N,10] and `trans` [N,3] (zeros when absent).
    #[arg(long, value_name = "IN.safetensors")]
    params: PathBuf,
    /// Where to write `vertices`, `joints` and `keypoints21`.
    #[arg(long, value_name = "OUT.safetensors")]
    out: PathBuf,
    /// A MANO asset (e.g. a converted MANO_RIGHT); default: the bundled procedural hand.
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
}

/// Batch items per skinning dispatch: well inside every adapter's storage
/// binding limit (4096 × 778 × 3 floats = 38 MB).
const CHUNK: usize = 4096;

/// The largest magnitude of an `lbs` input value.
const MAX_INPUT: f32 = 1000.0;

pub fn run(cmd: ManoCommand) -> anyhow::Result<()> {
    match cmd {
        ManoCommand::Export(args) => {
            crate::mano::procedural::right_hand().save(&args.out)?;
            eprintln!(
                "wrote the procedural MANO right hand to {}",
                args.out.display()
            );
            Ok(())
        }
        ManoCommand::Check(args) => {
            let asset = ManoAsset::load(&args.path)?;
            let v = &asset.arrays.v_template;
            let mut lo = [f32::MAX; 3];
            let mut hi = [f32::MIN; 3];
            for p in v.chunks(3) {
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
            println!(
                "{}: valid MANO asset: {NUM_VERTS} vertices, {} faces, {NUM_JOINTS} joints, \
                 PCA pose basis {}",
                args.path.display(),
                asset.faces.len(),
                if asset.hands_components.is_some() {
                    "present"
                } else {
                    "absent"
                }
            );
            println!(
                "template extent (m): x {:.4}..{:.4}, y {:.4}..{:.4}, z {:.4}..{:.4}",
                lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
            );
            Ok(())
        }
        ManoCommand::Lbs(args) => lbs(&args),
        ManoCommand::Render(args) => render(&args),
    }
}

fn lbs(args: &LbsArgs) -> anyhow::Result<()> {
    let asset = load_or_procedural(args.mano.as_deref())?;
    let inputs = read_safetensors(&args.params)?;
    let src = args.params.display().to_string();
    let pose = float_input(&inputs, &src, "pose", POSE_DIM, None)?;
    let n = pose.len() / POSE_DIM;
    let betas = float_input(&inputs, &src, "betas", NUM_BETAS, Some(n))?;
    let trans = float_input(&inputs, &src, "trans", 3, Some(n))?;

    let ctx = Context::new()?;
    let model = asset.model(&ctx)?;
    let (mut vertices, mut joints, mut keypoints) = (Vec::new(), Vec::new(), Vec::new());
    for start in (0..n).step_by(CHUNK) {
        let b = CHUNK.min(n - start);
        let slice = |data: &[f32], w: usize| {
            Tensor::from_slice(&ctx, &data[start * w..(start + b) * w], &[b, w])
        };
        let out = model.forward(
            &slice(&pose, POSE_DIM)?,
            &slice(&betas, NUM_BETAS)?,
            &slice(&trans, 3)?,
        )?;
        let kp = keypoints21(&out.vertices, &out.joints, &MANO_FINGERTIPS)?;
        vertices.extend(out.vertices.to_vec()?);
        joints.extend(out.joints.to_vec()?);
        keypoints.extend(kp.to_vec()?);
    }
    if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
        bail!(
            "skinning hand {} of {} gave a non-finite vertex; check its pose, betas and trans \
             (and the asset)",
            i / (NUM_VERTS * 3),
            src
        );
    }
    let mut outputs = BTreeMap::new();
    for (name, data, rows) in [
        ("vertices", vertices, NUM_VERTS),
        ("joints", joints, NUM_JOINTS),
        ("keypoints21", keypoints, 21),
    ] {
        outputs.insert(
            name.to_string(),
            HostTensor::F32 {
                shape: vec![n, rows, 3],
                data,
            },
        );
    }
    write_safetensors(&args.out, &outputs)?;
    eprintln!(
        "skinned {n} hands with {}: wrote vertices [{n}, {NUM_VERTS}, 3], joints [{n}, {NUM_JOINTS}, 3], \
         keypoints21 [{n}, 21, 3] to {}",
        args.mano
            .as_ref()
            .map_or("the procedural hand".to_string(), |p| p.display().to_string()),
        args.out.display()
    );
    Ok(())
}

/// A float input [N, width]; absent optional inputs are zeros of `rows` rows.
fn float_input(
    inputs: &BTreeMap<String, HostTensor>,
    src: &str,
    name: &str,
    width: usize,
    rows: Option<usize>,
) -> anyhow::Result<Vec<f32>> {
    let Some(t) = inputs.get(name) else {
        return match rows {
            Some(n) => Ok(vec![0.0; n * width]),
            None => {
                let have: Vec<&String> = inputs.keys().collect();
                bail!("{src}: missing tensor {name:?} [N, {width}] (the file has {have:?})")
            }
        };
    };
    let HostTensor::F32 { shape, data } = t else {
        bail!("{src}: tensor {name:?} must be a float tensor [N, {width}], got integers");
    };
    let ok = shape.len() == 2 && shape[1] == width && rows.is_none_or(|n| shape[0] == n);
    if !ok {
        let want = rows.map_or("N".to_string(), |n| n.to_string());
        bail!("{src}: tensor {name:?} has shape {shape:?}; expected [{want}, {width}]");
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        bail!("{src}: tensor {name:?} has a non-finite value at flat index {i}");
    }
    // Axis-angle beyond a few turns, shape coefficients beyond ±MAX_INPUT
    // standard deviations or translations beyond MAX_INPUT metres only lose
    // precision in f32 (1e30 rad gives NaN vertices).
    if let Some(i) = data.iter().position(|v| v.abs() > MAX_INPUT) {
        bail!(
            "{src}: tensor {name:?} has the value {:e} at [{}, {}], beyond ±{MAX_INPUT} \
             (radians, shape coefficients or metres)",
            data[i],
            i / width,
            i % width
        );
    }
    Ok(data.clone())
}

fn render(args: &RenderArgs) -> anyhow::Result<()> {
    use crate::render::{png_io, render_hand_views, Camera, Intrinsics, Rasterizer};
    let asset = load_or_procedural(args.mano.as_deref())?;
    let names: Vec<&str> = args
        .poses
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    let mut poses = Vec::new();
    for name in &names {
        let Some(p) = crate::mano::poses::by_name(name) else {
            let known: Vec<&str> = crate::mano::poses::ALL.iter().map(|(n, _)| *n).collect();
            bail!("unknown pose {name:?}; known: {}", known.join(", "));
        };
        poses.extend_from_slice(p);
    }
    if names.is_empty() {
        bail!("--poses {:?} names no pose", args.poses);
    }
    let n = names.len();
    let ctx = Context::new()?;
    let model = asset.model(&ctx)?;
    let out = model.forward(
        &Tensor::from_slice(&ctx, &poses, &[n, POSE_DIM])?,
        &Tensor::zeros(&ctx, &[n, NUM_BETAS]),
        &Tensor::zeros(&ctx, &[n, 3]),
    )?;
    let vertices = out.vertices.to_vec()?;
    let faces: Vec<u32> = asset.faces.iter().flatten().copied().collect();
    let rasterizer = Rasterizer::new(&ctx)?;
    // A camera 40 cm above the back of the flat hand (+y in MANO's frame),
    // looking at the middle of the hand, fingers pointing up in the image.
    let intr = Intrinsics::centred(args.size as f32 * 1.5, args.size, args.size);
    let centre = glam::Vec3::new(0.01, 0.0, 0.0);
    let camera = Camera::look_at(
        intr,
        centre + glam::Vec3::new(0.0, 0.35, 0.0),
        centre,
        glam::Vec3::new(-1.0, 0.0, 0.0),
    )?;
    let mut views = Vec::new();
    for v in vertices.chunks(NUM_VERTS * 3) {
        views.push(render_hand_views(&rasterizer, &camera, v, &faces, None)?);
    }
    let tops: Vec<&png_io::Image> = views.iter().map(|v| &v[0]).collect();
    let sides: Vec<&png_io::Image> = views.iter().map(|v| &v[1]).collect();
    let rows = [
        png_io::strip(&tops, 4, [255, 255, 255])?,
        png_io::strip(&sides, 4, [255, 255, 255])?,
    ];
    let picture = png_io::grid(&[&rows[0], &rows[1]], 1, 4, [255, 255, 255])?;
    picture.write_png(&args.out)?;
    eprintln!(
        "wrote {} ({} poses: {})",
        args.out.display(),
        n,
        names.join(", ")
    );
    Ok(())
}
