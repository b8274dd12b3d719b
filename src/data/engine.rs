//! The data engine (paper §3.4, SPEC §5): per-vertex contact labels and a
//! contact point per frame from MANO parameters, camera intrinsics and a
//! binary object mask per frame.
//!
//! Per frame t:
//! 1. skin the hand (`ManoModel`; the hand is in the camera frame, and the
//!    camera has identity extrinsics: the first-frame camera);
//! 2. render the hand's id mask and depth (`Rasterizer`, labels only) and
//!    compute per-vertex visibility from the depth (`visibility_eps`);
//! 3. contact region = hand mask ∩ jitter(object mask). The paper adds
//!    gaussian noise at the mask boundary to get a dense contact region; here
//!    the jitter is a deterministic dilation of the object mask by a disc of
//!    integer radius r_t ∈ [jitter_min, jitter_max] pixels, drawn per frame
//!    from SplitMix64 seeded by (seed, t) only, so one frame's radius does
//!    not depend on the clip length or on the other frames;
//! 4. a vertex is in contact when it is visible and its pixel lies in the
//!    contact region. The hand mask is point-sampled at pixel centres, so a
//!    visible vertex on the silhouette may fall on a pixel just outside it:
//!    membership uses the hand mask dilated by one pixel (the radius-1 disc:
//!    the pixel and its 4 neighbours). Only the vertices' pixels are queried
//!    (`in_dilated`), so no dilated image is built;
//! 5. contact point = centroid of the contact vertices (camera frame, metres).
//!
//! Frames without contact vertices: datasets must not hold NaN, so their
//! contact point is (0, 0, 0) and `has_contact` is 0; consumers must read the
//! flag, never the zeros.

use std::sync::Arc;

use glam::Mat4;

use super::shuffle::SplitMix64;
use crate::mano::ManoAsset;
use crate::ops::lbs::{ManoModel, NUM_BETAS, NUM_VERTS, POSE_DIM};
use crate::render::{Camera, Intrinsics, Mesh, Rasterizer, RenderOptions};
use crate::runtime::{shape_err, Context, Result, Tensor};

/// Per-frame MANO parameters packed as pose (48) + betas (10) + trans (3).
pub const MANO_PARAMS: usize = POSE_DIM + NUM_BETAS + 3;

/// Hands skinned per dispatch (well inside every storage binding limit).
const SKIN_CHUNK: usize = 1024;

/// Tunables of the engine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineConfig {
    /// Smallest boundary-jitter dilation radius (pixels).
    pub jitter_min: u32,
    /// Largest boundary-jitter dilation radius (pixels, jitter_min ≤ it ≤ 64).
    pub jitter_max: u32,
    /// Seed of the per-frame jitter radii.
    pub seed: u64,
    /// Depth tolerance of vertex visibility (metres): well below a finger's
    /// thickness (~1.5 cm), above a sloped surface's depth change over half a
    /// pixel.
    pub visibility_eps: f32,
}

impl Default for EngineConfig {
    fn default() -> EngineConfig {
        EngineConfig {
            jitter_min: 1,
            jitter_max: 3,
            seed: 0,
            visibility_eps: 0.005,
        }
    }
}

impl EngineConfig {
    fn validate(&self) -> Result<()> {
        if self.jitter_min > self.jitter_max || self.jitter_max > 64 {
            return Err(shape_err(
                "EngineConfig",
                format!(
                    "jitter radius range [{}, {}] must satisfy min <= max <= 64 pixels",
                    self.jitter_min, self.jitter_max
                ),
            ));
        }
        if !(self.visibility_eps.is_finite() && self.visibility_eps >= 0.0) {
            return Err(shape_err(
                "EngineConfig",
                format!(
                    "visibility_eps {} must be finite and >= 0",
                    self.visibility_eps
                ),
            ));
        }
        Ok(())
    }
}

/// One clip of T frames on the host.
#[derive(Clone, Copy, Debug)]
pub struct ClipInput<'a> {
    /// [T, 48] axis-angle, camera frame.
    pub pose: &'a [f32],
    /// [T, 10]
    pub betas: &'a [f32],
    /// [T, 3] metres, camera frame.
    pub trans: &'a [f32],
    /// The camera; its width and height are the mask's W and H.
    pub intrinsics: Intrinsics,
    /// [T, H, W], nonzero = object.
    pub object_mask: &'a [u8],
}

/// What the engine labels, per frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipContacts {
    pub frames: usize,
    /// [T, 778], 0 / 1.
    pub contacts: Vec<u8>,
    /// [T, 3]; zeros where `has_contact` is 0.
    pub contact_points: Vec<f32>,
    /// `[T]`, 0 / 1: whether frame t has any contact vertex.
    pub has_contact: Vec<u8>,
    /// [T, 778], 0 / 1: the camera sees the vertex.
    pub visible: Vec<u8>,
    /// `[T]`: the boundary-jitter radius used (pixels).
    pub jitter_radius: Vec<u32>,
}

/// Splits packed parameters [T, 61] into pose [T, 48], betas [T, 10] and
/// trans [T, 3].
pub fn split_mano_params(params: &[f32]) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
    if !params.len().is_multiple_of(MANO_PARAMS) {
        return Err(shape_err(
            "split_mano_params",
            format!(
                "{} values is not a whole number of [{MANO_PARAMS}] rows",
                params.len()
            ),
        ));
    }
    let (mut pose, mut betas, mut trans) = (Vec::new(), Vec::new(), Vec::new());
    for row in params.chunks(MANO_PARAMS) {
        pose.extend_from_slice(&row[..POSE_DIM]);
        betas.extend_from_slice(&row[POSE_DIM..POSE_DIM + NUM_BETAS]);
        trans.extend_from_slice(&row[POSE_DIM + NUM_BETAS..]);
    }
    Ok((pose, betas, trans))
}

/// The boundary-jitter radius of frame `frame`: uniform in [min, max],
/// a function of (seed, frame) only.
pub fn jitter_radius(seed: u64, frame: usize, min: u32, max: u32) -> u32 {
    let mut rng = SplitMix64::new(seed ^ (frame as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
    rng.next_u64();
    min + rng.below((max - min + 1) as usize) as u32
}

/// `mask` [H, W] dilated by the disc of radius `r` pixels (dx² + dy² ≤ r²).
pub fn dilate(mask: &[bool], width: usize, height: usize, r: u32) -> Vec<bool> {
    let r = r as isize;
    let offsets: Vec<(isize, isize)> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| dx * dx + dy * dy <= r * r)
        .collect();
    let mut out = vec![false; mask.len()];
    for y in 0..height as isize {
        for x in 0..width as isize {
            if !mask[y as usize * width + x as usize] {
                continue;
            }
            for &(dx, dy) in &offsets {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && (u as usize) < width && (v as usize) < height {
                    out[v as usize * width + u as usize] = true;
                }
            }
        }
    }
    out
}

/// Whether pixel (x, y) lies in `mask` [H, W] dilated by the disc of radius
/// `r`, i.e. some mask pixel is within distance r: `dilate` at one pixel,
/// without building the whole image.
pub fn in_dilated(mask: &[bool], width: usize, height: usize, x: usize, y: usize, r: u32) -> bool {
    let r = r as isize;
    let (x, y) = (x as isize, y as isize);
    for dy in -r..=r {
        let v = y + dy;
        if v < 0 || v >= height as isize {
            continue;
        }
        for dx in -r..=r {
            let u = x + dx;
            if dx * dx + dy * dy <= r * r
                && u >= 0
                && u < width as isize
                && mask[v as usize * width + u as usize]
            {
                return true;
            }
        }
    }
    false
}

/// The skinning model, mesh faces and rasteriser, built once per run.
pub struct DataEngine {
    ctx: Arc<Context>,
    model: ManoModel,
    faces: Vec<u32>,
    rasterizer: Rasterizer,
}

impl DataEngine {
    pub fn new(ctx: &Arc<Context>, asset: &ManoAsset) -> Result<DataEngine> {
        Ok(DataEngine {
            ctx: ctx.clone(),
            model: asset.model(ctx)?,
            faces: asset.faces.iter().flatten().copied().collect(),
            rasterizer: Rasterizer::new(ctx)?,
        })
    }

    /// Skinned vertices [T, 778, 3] of `pose` [T, 48], `betas` [T, 10] and
    /// `trans` [T, 3].
    pub fn skin(&self, pose: &[f32], betas: &[f32], trans: &[f32]) -> Result<Vec<f32>> {
        let op = "DataEngine::skin";
        let t = pose.len() / POSE_DIM;
        if pose.len() != t * POSE_DIM || betas.len() != t * NUM_BETAS || trans.len() != t * 3 {
            return Err(shape_err(
                op,
                format!(
                    "pose has {} values, betas {}, trans {}: expected [T, {POSE_DIM}], \
                     [T, {NUM_BETAS}], [T, 3] with one T",
                    pose.len(),
                    betas.len(),
                    trans.len()
                ),
            ));
        }
        if let Some(i) = [pose, betas, trans]
            .iter()
            .position(|d| d.iter().any(|v| !v.is_finite()))
        {
            let name = ["pose", "betas", "trans"][i];
            return Err(shape_err(op, format!("{name} has a non-finite value")));
        }
        let mut vertices = Vec::with_capacity(t * NUM_VERTS * 3);
        for start in (0..t).step_by(SKIN_CHUNK) {
            let b = SKIN_CHUNK.min(t - start);
            let slice = |data: &[f32], w: usize| {
                Tensor::from_slice(&self.ctx, &data[start * w..(start + b) * w], &[b, w])
            };
            let out = self.model.forward(
                &slice(pose, POSE_DIM)?,
                &slice(betas, NUM_BETAS)?,
                &slice(trans, 3)?,
            )?;
            vertices.extend(out.vertices.to_vec()?);
        }
        Ok(vertices)
    }

    /// Labels a clip given by MANO parameters.
    pub fn contacts(&self, clip: &ClipInput, config: &EngineConfig) -> Result<ClipContacts> {
        let vertices = self.skin(clip.pose, clip.betas, clip.trans)?;
        self.contacts_of_vertices(&vertices, clip.intrinsics, clip.object_mask, config)
    }

    /// Labels a clip given by skinned hand vertices [T, 778, 3] (camera frame).
    pub fn contacts_of_vertices(
        &self,
        vertices: &[f32],
        intrinsics: Intrinsics,
        object_mask: &[u8],
        config: &EngineConfig,
    ) -> Result<ClipContacts> {
        self.contacts_of_vertices_occluded(vertices, intrinsics, object_mask, None, config)
    }

    /// `contacts_of_vertices` when the object's depth is known too
    /// (`object_depth` [T, H, W], camera-frame z of the object's nearest
    /// surface where `object_mask` is set), as in a rendered world: the hand
    /// and the object then occlude each other the way segmentation masks of
    /// a real frame do. Hand pixels and vertices behind the object are not
    /// hand, and object pixels behind the hand are not object, so the
    /// contact region is the band the boundary jitter spreads across the
    /// hand–object boundary (paper §3.4), not every hand vertex over the
    /// object's silhouette.
    pub fn contacts_of_vertices_occluded(
        &self,
        vertices: &[f32],
        intrinsics: Intrinsics,
        object_mask: &[u8],
        object_depth: Option<&[f32]>,
        config: &EngineConfig,
    ) -> Result<ClipContacts> {
        let op = "DataEngine::contacts";
        config.validate()?;
        let per_frame = NUM_VERTS * 3;
        let t = vertices.len() / per_frame;
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        if vertices.len() != t * per_frame || object_mask.len() != t * h * w {
            return Err(shape_err(
                op,
                format!(
                    "vertices has {} values and object_mask {}: expected [T, {NUM_VERTS}, 3] and \
                     [T, {h}, {w}] (the camera's image) with one T",
                    vertices.len(),
                    object_mask.len()
                ),
            ));
        }
        if let Some(d) = object_depth {
            if d.len() != object_mask.len() {
                return Err(shape_err(
                    op,
                    format!(
                        "object_depth has {} values, object_mask {}: expected one [T, {h}, {w}] \
                         shape",
                        d.len(),
                        object_mask.len()
                    ),
                ));
            }
        }
        let camera = Camera::new(intrinsics, Mat4::IDENTITY)?;
        let options = RenderOptions::labels();
        let mut out = ClipContacts {
            frames: t,
            contacts: vec![0; t * NUM_VERTS],
            contact_points: vec![0.0; t * 3],
            has_contact: vec![0; t],
            visible: vec![0; t * NUM_VERTS],
            jitter_radius: vec![0; t],
        };
        for f in 0..t {
            let verts = &vertices[f * per_frame..(f + 1) * per_frame];
            let mesh = Mesh::from_flat(verts, &self.faces)?;
            let frame = self.rasterizer.render(&camera, &[&mesh], &options)?;
            let mut visible =
                frame.vertex_visibility(&camera, &mesh.positions, config.visibility_eps)?;
            let mut hand = frame.mask(1);
            let r = jitter_radius(config.seed, f, config.jitter_min, config.jitter_max);
            let mut object: Vec<bool> = object_mask[f * h * w..(f + 1) * h * w]
                .iter()
                .map(|&m| m != 0)
                .collect();
            if let Some(depth) = object_depth {
                let depth = &depth[f * h * w..(f + 1) * h * w];
                let eps = config.visibility_eps;
                for i in 0..h * w {
                    if hand[i] && object[i] {
                        // Whichever surface is nearer owns the pixel.
                        if depth[i] < frame.depth[i] {
                            hand[i] = false;
                        } else {
                            object[i] = false;
                        }
                    }
                }
                for (v, p) in mesh.positions.iter().enumerate() {
                    let Some([u, vv, z]) = camera.project((*p).into()) else {
                        continue;
                    };
                    if let Some((x, y)) = camera.pixel_of(u, vv) {
                        let i = y as usize * w + x as usize;
                        if object_mask[f * h * w + i] != 0 && z > depth[i] + eps {
                            visible[v] = false;
                        }
                    }
                }
            }
            out.jitter_radius[f] = r;
            let mut sum = [0.0f64; 3];
            let mut count = 0usize;
            for (v, p) in mesh.positions.iter().enumerate() {
                if !visible[v] {
                    continue;
                }
                out.visible[f * NUM_VERTS + v] = 1;
                let Some([u, vv, _]) = camera.project((*p).into()) else {
                    continue;
                };
                let Some((x, y)) = camera.pixel_of(u, vv) else {
                    continue;
                };
                let (x, y) = (x as usize, y as usize);
                if in_dilated(&hand, w, h, x, y, 1) && in_dilated(&object, w, h, x, y, r) {
                    out.contacts[f * NUM_VERTS + v] = 1;
                    for (s, &x) in sum.iter_mut().zip(p) {
                        *s += x as f64;
                    }
                    count += 1;
                }
            }
            if count > 0 {
                out.has_contact[f] = 1;
                for (o, s) in out.contact_points[f * 3..f * 3 + 3].iter_mut().zip(sum) {
                    *o = (s / count as f64) as f32;
                }
            }
        }
        Ok(out)
    }
}
