//! Figure-6-style pictures of a predicted interaction trajectory: for the
//! frames t = 5, 15, 25 (of 30, scaled to T) the hand in the first-frame
//! camera view, the same hand turned 90° (side view), and the frame's
//! contact map in red on the flat hand seen from the palm; one row for the
//! prediction and, when known, one for the ground truth below it.

use glam::Vec3;

use crate::model::trajectory::{BETAS, DIM};
use crate::ops::lbs::NUM_VERTS;
use crate::render::Rasterizer;
use crate::render::{contact_colors, png_io, render_hand_views, Camera, Image, Intrinsics};

use super::HandSkinner;

/// The frames the figure shows: 5, 15 and 25 of a 30-frame clip, scaled to
/// `frames` (and kept inside it).
pub fn figure_frames(frames: usize) -> Vec<usize> {
    let mut out: Vec<usize> = [5usize, 15, 25]
        .iter()
        .map(|&t| ((t * frames) as f64 / 30.0).round() as usize)
        .map(|t| t.min(frames.saturating_sub(1)))
        .collect();
    out.dedup();
    out
}

/// One trajectory with its contacts (logits, or 0/1 labels; > 0.5 after a
/// sigmoid, i.e. a value > 0 for logits, is contact).
pub struct FigureRow<'a> {
    /// [T, 70]
    pub trajectory: &'a [f32],
    /// [T, 778]
    pub contacts: &'a [f32],
    /// true: `contacts` are logits; false: labels / probabilities.
    pub logits: bool,
}

impl FigureRow<'_> {
    pub fn contact_at(&self, t: usize) -> Vec<bool> {
        let th = if self.logits { 0.0 } else { 0.5 };
        self.contacts[t * NUM_VERTS..(t + 1) * NUM_VERTS]
            .iter()
            .map(|&v| v > th)
            .collect()
    }
}

/// The picture: one strip per row (prediction, then ground truth), each
/// [camera, side, contact] × figure frames, `size` pixels per view.
pub fn render_figure(
    rasterizer: &Rasterizer,
    skinner: &HandSkinner,
    rows: &[FigureRow],
    size: u32,
) -> anyhow::Result<Image> {
    let Some(first) = rows.first() else {
        anyhow::bail!("figure: no trajectory to draw");
    };
    let frames = first.trajectory.len() / DIM;
    if frames == 0 {
        anyhow::bail!("figure: the trajectory has no frames");
    }
    for row in rows {
        if row.trajectory.len() != frames * DIM || row.contacts.len() != frames * NUM_VERTS {
            anyhow::bail!(
                "figure: rows differ in length ({} trajectory and {} contact values; \
                 expected {frames} frames of {DIM} and {NUM_VERTS})",
                row.trajectory.len(),
                row.contacts.len()
            );
        }
    }
    let shown = figure_frames(frames);
    // Frame the camera on the last row (ground truth when present): all rows
    // then share one viewpoint.
    let anchor = rows.last().unwrap();
    let anchor_v = skinner
        .skin(anchor.trajectory, "figure trajectory")?
        .vertices;
    let camera = framing_camera(&anchor_v, &shown, size)?;
    let mut strips = Vec::new();
    for row in rows {
        let skinned = skinner.skin(row.trajectory, "figure trajectory")?;
        let mut tiles = Vec::new();
        for &t in &shown {
            let v = &skinned.vertices[t * NUM_VERTS * 3..(t + 1) * NUM_VERTS * 3];
            let [cam, side] = render_hand_views(rasterizer, &camera, v, &skinner.faces, None)?;
            tiles.push(cam);
            tiles.push(side);
            tiles.push(contact_view(rasterizer, skinner, row, t, size)?);
        }
        let refs: Vec<&Image> = tiles.iter().collect();
        strips.push(png_io::strip(&refs, 4, [255, 255, 255])?);
    }
    let refs: Vec<&Image> = strips.iter().collect();
    png_io::grid(&refs, 1, 6, [200, 200, 200])
}

/// A camera at the first-frame camera's centre (the trajectory's origin)
/// looking at the hands of the shown frames, with a focal length that
/// fits them into the picture.
fn framing_camera(vertices: &[f32], shown: &[usize], size: u32) -> anyhow::Result<Camera> {
    let mut pts = Vec::new();
    for &t in shown {
        for p in vertices[t * NUM_VERTS * 3..(t + 1) * NUM_VERTS * 3].chunks_exact(3) {
            pts.push(Vec3::new(p[0], p[1], p[2]));
        }
    }
    let centre = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
    let mut dist = centre.length();
    let mut eye = Vec3::ZERO;
    if dist < 0.05 || centre.z < 0.02 {
        // Hand at or behind the camera centre: step back along −z.
        eye = centre - Vec3::new(0.0, 0.0, 0.4);
        dist = 0.4;
    }
    let radius = pts
        .iter()
        .map(|p| (*p - centre).length())
        .fold(0.0f32, f32::max)
        .max(0.02);
    let f = 0.45 * size as f32 * dist / radius;
    let intr = Intrinsics::centred(f, size, size);
    Ok(
        Camera::look_at(intr, eye, centre, Vec3::new(0.0, -1.0, 0.0))?
            .with_depth_range((dist - 2.0 * radius).max(0.005), dist + 4.0 * radius + 1.0)?,
    )
}

/// The contact map of frame `t` on the flat hand (zero pose, the frame's
/// betas) seen from the palm side, fingers up.
fn contact_view(
    rasterizer: &Rasterizer,
    skinner: &HandSkinner,
    row: &FigureRow,
    t: usize,
    size: u32,
) -> anyhow::Result<Image> {
    let mut flat = vec![0.0f32; DIM];
    flat[BETAS].copy_from_slice(&row.trajectory[t * DIM + BETAS.start..t * DIM + BETAS.end]);
    let v = skinner.skin(&flat, "flat hand")?.vertices;
    let colors: Vec<f32> = contact_colors(&row.contact_at(t))
        .into_iter()
        .flatten()
        .collect();
    let centre = v
        .chunks_exact(3)
        .fold(Vec3::ZERO, |a, p| a + Vec3::new(p[0], p[1], p[2]))
        / NUM_VERTS as f32;
    let intr = Intrinsics::centred(size as f32 * 1.5, size, size);
    let camera = Camera::look_at(
        intr,
        centre + Vec3::new(0.0, -0.35, 0.0),
        centre,
        Vec3::new(-1.0, 0.0, 0.0),
    )?;
    let [palm, _] = render_hand_views(rasterizer, &camera, &v, &skinner.faces, Some(&colors))?;
    Ok(palm)
}
