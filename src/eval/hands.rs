//! Trajectories (SPEC §4 layout) to MANO meshes and 21 keypoints: pose =
//! trajectory[0..48], betas = [48..58], trans = [58..61] per frame, skinned
//! with `ops::lbs` in chunks that stay inside every adapter's buffer limits.

use std::sync::Arc;

use anyhow::bail;

use crate::mano::ManoAsset;
use crate::model::trajectory::{BETAS, DIM, HAND_TRANS, POSE};
use crate::ops::lbs::{keypoints21, ManoModel, MANO_FINGERTIPS, NUM_VERTS};
use crate::runtime::{Context, Tensor};

/// Frames skinned per dispatch (4096 × 778 × 3 floats = 38 MB).
const CHUNK: usize = 4096;

/// Skinned output of a set of frames.
pub struct Skinned {
    /// [N, 778, 3], metres.
    pub vertices: Vec<f32>,
    /// [N, 21, 3] OpenPose keypoints, metres.
    pub keypoints: Vec<f32>,
}

/// A MANO model on the device, with the asset's faces.
pub struct HandSkinner {
    ctx: Arc<Context>,
    model: ManoModel,
    pub faces: Vec<u32>,
}

impl HandSkinner {
    pub fn new(ctx: &Arc<Context>, asset: &ManoAsset) -> anyhow::Result<HandSkinner> {
        Ok(HandSkinner {
            ctx: ctx.clone(),
            model: asset.model(ctx)?,
            faces: asset.faces.iter().flatten().copied().collect(),
        })
    }

    /// Skins N = trajectory.len() / 70 frames of trajectory vectors.
    pub fn skin(&self, trajectory: &[f32], what: &str) -> anyhow::Result<Skinned> {
        if !trajectory.len().is_multiple_of(DIM) {
            bail!(
                "{what}: {} trajectory values is not a whole number of {DIM}-dim frames",
                trajectory.len()
            );
        }
        let n = trajectory.len() / DIM;
        if let Some(i) = trajectory.iter().position(|v| !v.is_finite()) {
            bail!(
                "{what}: non-finite trajectory value {} at frame {} dim {}",
                trajectory[i],
                i / DIM,
                i % DIM
            );
        }
        let cols = |r: std::ops::Range<usize>| -> Vec<f32> {
            trajectory
                .chunks_exact(DIM)
                .flat_map(|f| f[r.clone()].iter().copied())
                .collect()
        };
        let (pose, betas, trans) = (cols(POSE), cols(BETAS), cols(HAND_TRANS));
        let mut out = Skinned {
            vertices: Vec::with_capacity(n * NUM_VERTS * 3),
            keypoints: Vec::with_capacity(n * 21 * 3),
        };
        for start in (0..n).step_by(CHUNK) {
            let b = CHUNK.min(n - start);
            let slice = |d: &[f32], w: usize| {
                Tensor::from_slice(&self.ctx, &d[start * w..(start + b) * w], &[b, w])
            };
            let m = self.model.forward(
                &slice(&pose, POSE.len())?,
                &slice(&betas, BETAS.len())?,
                &slice(&trans, 3)?,
            )?;
            let kp = keypoints21(&m.vertices, &m.joints, &MANO_FINGERTIPS)?;
            out.vertices.extend(m.vertices.to_vec()?);
            out.keypoints.extend(kp.to_vec()?);
        }
        Ok(out)
    }
}
