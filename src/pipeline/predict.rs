//! Outputs of one predicted clip: MANO parameters and contacts as
//! safetensors, per-frame meshes (PLY or OBJ) with contact as vertex
//! colour, and the Figure-6-style picture (with ground truth when known).
//! Also the one-clip batch of user-given inputs and the text hook.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::bail;

use crate::data::{ClipBatch, ClipLabels, FeatureDims};
use crate::eval::figure::{render_figure, FigureRow};
use crate::eval::figure_inputs::FigureInputs;
use crate::eval::mesh_io::write_mesh;
use crate::eval::HandSkinner;
use crate::model::trajectory::{BETAS, DIM, HAND_TRANS, POSE};
use crate::model::Prediction;
use crate::ops::lbs::NUM_VERTS;
use crate::render::{contact_colors, Rasterizer};
use crate::tensor_io::{write_safetensors, HostTensor};

/// Text features of an action text ("open the bottle"): the synthetic
/// world's fixed text embedding (`crate::synth::features::text_features`),
/// the one a synthetic dataset was built with.
pub fn text_features_for_action(action: &str, dims: FeatureDims) -> anyhow::Result<Vec<f32>> {
    let features = crate::synth::features::text_features(action)?;
    if features.len() != dims.text {
        bail!(
            "the built-in text embedding gives {} features but the dataset expects {}: \
             pass --text-features FILE.safetensors",
            features.len(),
            dims.text
        );
    }
    Ok(features)
}

/// A one-clip batch from user inputs: image features (and the goal image's,
/// for interpolation; the hand-removed variants get the same features),
/// text features and a contact point held over all `frames` (given on
/// every frame, so the models read it). The trajectory and contacts are
/// zeros (unknown).
pub fn single_clip_batch(
    dims: FeatureDims,
    frames: usize,
    image: &[f32],
    goal: Option<&[f32]>,
    text: &[f32],
    contact_point: [f32; 3],
) -> anyhow::Result<ClipBatch> {
    if image.len() != dims.image || goal.is_some_and(|g| g.len() != dims.image) {
        bail!(
            "image features have {} values (goal {:?}); the model expects {}",
            image.len(),
            goal.map(|g| g.len()),
            dims.image
        );
    }
    if text.len() != dims.text {
        bail!(
            "text features have {} values; the model expects {}",
            text.len(),
            dims.text
        );
    }
    let goal = goal.unwrap_or(image);
    Ok(ClipBatch {
        clips: vec![0],
        frames,
        dims,
        trajectory: vec![0.0; frames * dims.pose],
        raw_trajectory: None,
        contacts: vec![0.0; frames * dims.vertices],
        contact_known: vec![true; frames],
        contact_points: contact_point.repeat(frames),
        image_features: image.to_vec(),
        image_features_nohand: image.to_vec(),
        goal_features: goal.to_vec(),
        goal_features_nohand: goal.to_vec(),
        text_features: text.to_vec(),
        labels: vec![ClipLabels::default()],
        hand_visible: vec![true],
        // A user's clip has one image: what every stage after InterCode reads.
        frame_features: Vec::new(),
    })
}

/// Files one clip's outputs went to.
#[derive(Clone, Debug)]
pub struct PredictionFiles {
    pub parameters: PathBuf,
    pub meshes: Vec<PathBuf>,
    pub figure: PathBuf,
}

/// Ground truth of a dataset clip: trajectory [T, 70], contacts [T, 778].
pub struct GroundTruth<'a> {
    pub trajectory: &'a [f32],
    pub contacts: &'a [f32],
}

/// Writes clip `index` of `pred` to `out`: `prediction.safetensors` (pose
/// `[T,48]`, betas `[T,10]`, trans `[T,3]`, trajectory `[T,70]`, contact_logits
/// `[T,778]`, contacts `[T,778]` 0/1), `meshes/frame_XX.<ext>` and `figure.png`
/// (with `inputs` in its left column).
#[allow(clippy::too_many_arguments)]
pub fn write_prediction(
    rasterizer: &Rasterizer,
    skinner: &HandSkinner,
    pred: &Prediction,
    index: usize,
    gt: Option<GroundTruth>,
    inputs: &FigureInputs,
    out: &Path,
    mesh_ext: &str,
    figure_size: u32,
) -> anyhow::Result<PredictionFiles> {
    let t = pred.frames;
    let traj = &pred.trajectory[index * t * DIM..(index + 1) * t * DIM];
    let logits = &pred.contact_logits[index * t * NUM_VERTS..(index + 1) * t * NUM_VERTS];
    let cols = |r: std::ops::Range<usize>| -> Vec<f32> {
        traj.chunks_exact(DIM)
            .flat_map(|f| f[r.clone()].iter().copied())
            .collect()
    };
    let f32t = |shape: Vec<usize>, data: Vec<f32>| HostTensor::F32 { shape, data };
    let mut tensors = BTreeMap::new();
    tensors.insert("pose".into(), f32t(vec![t, 48], cols(POSE)));
    tensors.insert("betas".into(), f32t(vec![t, 10], cols(BETAS)));
    tensors.insert("trans".into(), f32t(vec![t, 3], cols(HAND_TRANS)));
    tensors.insert("trajectory".into(), f32t(vec![t, DIM], traj.to_vec()));
    tensors.insert(
        "contact_logits".into(),
        f32t(vec![t, NUM_VERTS], logits.to_vec()),
    );
    tensors.insert(
        "contacts".into(),
        HostTensor::U32 {
            shape: vec![t, NUM_VERTS],
            data: logits.iter().map(|&l| (l > 0.0) as u32).collect(),
        },
    );
    let parameters = out.join("prediction.safetensors");
    write_safetensors(&parameters, &tensors)?;

    let skinned = skinner.skin(traj, "predicted trajectory")?;
    let mut meshes = Vec::new();
    for f in 0..t {
        let contact: Vec<bool> = logits[f * NUM_VERTS..(f + 1) * NUM_VERTS]
            .iter()
            .map(|&l| l > 0.0)
            .collect();
        let path = out.join("meshes").join(format!("frame_{f:02}.{mesh_ext}"));
        write_mesh(
            &path,
            &skinned.vertices[f * NUM_VERTS * 3..(f + 1) * NUM_VERTS * 3],
            &skinner.faces,
            Some(&contact_colors(&contact)),
        )?;
        meshes.push(path);
    }

    let mut rows = vec![FigureRow {
        label: "predicted",
        trajectory: traj,
        contacts: logits,
        logits: true,
    }];
    if let Some(g) = gt {
        rows.push(FigureRow {
            label: "ground truth",
            trajectory: g.trajectory,
            contacts: g.contacts,
            logits: false,
        });
    }
    let figure = out.join("figure.png");
    render_figure(rasterizer, skinner, &rows, inputs, figure_size)?.write_png(&figure)?;
    Ok(PredictionFiles {
        parameters,
        meshes,
        figure,
    })
}
