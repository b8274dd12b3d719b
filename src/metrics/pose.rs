//! MPJPE and PA-MPJPE (SPEC §6) of keypoint trajectories [clips, frames,
//! joints, 3] in metres (21 OpenPose keypoints in the first-frame camera
//! frame, from `ops::lbs::keypoints21`), reported in centimetres.
//!
//! MPJPE of a clip: the mean |pred − gt| over all its frames and joints.
//! PA-MPJPE of a clip: the same after ONE similarity transform (Umeyama,
//! `procrustes.rs`) fitted over the whole trajectory, all frames × joints
//! together, so it removes a global placement/scale error but not motion
//! errors within the clip. Split figures are means over clips; clips have
//! equal frame and joint counts, so this is also the mean over all entries.
//!
//! Device path: `clip_moments` reduces each clip to its centroids and
//! cross-covariance, the host solves the 3×3 SVDs, `joint_errors` sums the
//! plain and aligned distances per (clip, frame). Two small readbacks.

use crate::runtime::{grid_1d, shape_err, DType, Kernel, Result, Tensor};

use super::procrustes::{umeyama, Moments, Similarity};
use super::SOURCE;

crate::params! {
    /// Parameters of `clip_moments` and `joint_errors` (`kernels/metrics.wgsl`).
    pub(crate) struct PoseParams = PoseParams {
        clips: u32,
        frames: u32,
        joints: u32,
        _pad: u32,
    }
}

pub(super) const CLIP_MOMENTS: Kernel<PoseParams> = Kernel::new(SOURCE, "clip_moments");
pub(super) const JOINT_ERRORS: Kernel<PoseParams> = Kernel::new(SOURCE, "joint_errors");

const WG: u32 = 64;
const CM_PER_M: f64 = 100.0;

/// Errors of a batch of clips, in cm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseErrors {
    pub clips: usize,
    pub frames: usize,
    pub joints: usize,
    /// Per clip.
    pub mpjpe_cm: Vec<f64>,
    /// Per clip.
    pub pa_mpjpe_cm: Vec<f64>,
    /// Per (clip, frame), the mean over joints, [clips * frames].
    pub frame_mpjpe_cm: Vec<f64>,
}

impl PoseErrors {
    /// From per-(clip, frame) sums of distances in metres.
    fn from_sums(
        clips: usize,
        frames: usize,
        joints: usize,
        plain: impl Fn(usize) -> f64,
        aligned: impl Fn(usize) -> f64,
    ) -> PoseErrors {
        let per_clip = |sum: &dyn Fn(usize) -> f64| -> Vec<f64> {
            (0..clips)
                .map(|c| {
                    let total: f64 = (0..frames).map(|f| sum(c * frames + f)).sum();
                    CM_PER_M * total / (frames * joints) as f64
                })
                .collect()
        };
        PoseErrors {
            clips,
            frames,
            joints,
            mpjpe_cm: per_clip(&plain),
            pa_mpjpe_cm: per_clip(&aligned),
            frame_mpjpe_cm: (0..clips * frames)
                .map(|cf| CM_PER_M * plain(cf) / joints as f64)
                .collect(),
        }
    }
}

fn check_shapes(op: &str, pred: &[usize], gt: &[usize]) -> Result<(usize, usize, usize)> {
    if pred.len() != 4 || pred[3] != 3 || pred != gt {
        return Err(shape_err(
            op,
            format!(
                "pred {pred:?} and gt {gt:?} must both be [clips, frames, joints, 3] of one shape"
            ),
        ));
    }
    if pred[1] == 0 || pred[2] == 0 {
        return Err(shape_err(
            op,
            format!("pred {pred:?}: a clip needs at least one frame and one joint"),
        ));
    }
    Ok((pred[0], pred[1], pred[2]))
}

/// MPJPE, PA-MPJPE and per-frame MPJPE of device keypoints [N, T, J, 3].
pub fn pose_errors(pred: &Tensor, gt: &Tensor) -> Result<PoseErrors> {
    const OP: &str = "pose_errors";
    pred.expect_dtype(OP, "pred", DType::F32)?;
    gt.expect_dtype(OP, "gt", DType::F32)?;
    let (clips, frames, joints) = check_shapes(OP, pred.shape(), gt.shape())?;
    if clips == 0 {
        return Ok(PoseErrors {
            frames,
            joints,
            ..Default::default()
        });
    }
    let too_big = || shape_err(OP, format!("pred {:?} is too large", pred.shape()));
    let n_clips = u32::try_from(clips).map_err(|_| too_big())?;
    let n_rows = u32::try_from(clips * frames).map_err(|_| too_big())?;
    u32::try_from(pred.numel()).map_err(|_| too_big())?;
    let ctx = pred.ctx();
    let params = PoseParams {
        clips: n_clips,
        frames: frames as u32,
        joints: joints as u32,
        _pad: 0,
    };
    let label = format!("{OP} pred {:?}", pred.shape());

    let moments = Tensor::empty(ctx, &[clips, 5, 4], DType::F32);
    ctx.launch(&CLIP_MOMENTS)
        .label(&label)
        .params(&params)
        .bind(&[pred.buffer(), gt.buffer(), moments.buffer()])
        .grid(grid_1d(n_clips.div_ceil(WG)))?;
    let m = moments.to_vec()?;
    let rows: Vec<f32> = m
        .chunks_exact(20)
        .flat_map(|c| umeyama(&moments_of(c)).rows_f32())
        .collect();
    let transforms = Tensor::from_slice(ctx, &rows, &[clips, 3, 4])?;

    let errors = Tensor::empty(ctx, &[clips * frames, 2], DType::F32);
    ctx.launch(&JOINT_ERRORS)
        .label(&label)
        .params(&params)
        .bind(&[
            pred.buffer(),
            gt.buffer(),
            transforms.buffer(),
            errors.buffer(),
        ])
        .grid(grid_1d(n_rows.div_ceil(WG)))?;
    let e = errors.to_vec()?;
    Ok(PoseErrors::from_sums(
        clips,
        frames,
        joints,
        |cf| e[2 * cf] as f64,
        |cf| e[2 * cf + 1] as f64,
    ))
}

/// One clip's 20 floats from `clip_moments`.
fn moments_of(c: &[f32]) -> Moments {
    let v = |i: usize| c[i] as f64;
    Moments {
        mean_src: [v(0), v(1), v(2)],
        var_src: v(3),
        mean_dst: [v(4), v(5), v(6)],
        cross: [0, 1, 2].map(|a| [v(8 + 4 * a), v(9 + 4 * a), v(10 + 4 * a)]),
    }
}

/// The same errors on the host, in f64, for keypoints [N, T, J, 3] given as
/// flat slices with their shape.
pub fn pose_errors_host(pred: &[f32], gt: &[f32], shape: &[usize]) -> Result<PoseErrors> {
    const OP: &str = "pose_errors_host";
    let (clips, frames, joints) = check_shapes(OP, shape, shape)?;
    let n: usize = shape.iter().product();
    if pred.len() != n || gt.len() != n {
        return Err(shape_err(
            OP,
            format!(
                "{} predicted and {} ground-truth values for shape {shape:?} ({n} values)",
                pred.len(),
                gt.len()
            ),
        ));
    }
    let points = |d: &[f32]| -> Vec<[f64; 3]> {
        d.chunks_exact(3)
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
            .collect()
    };
    let (p, g) = (points(pred), points(gt));
    let per_clip = frames * joints;
    let sims: Vec<Similarity> = (0..clips)
        .map(|c| {
            let r = c * per_clip..(c + 1) * per_clip;
            umeyama(&Moments::of_points(&p[r.clone()], &g[r]))
        })
        .collect();
    let dist = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let row_sum = |cf: usize, aligned: bool| -> f64 {
        let sim = &sims[cf / frames];
        (cf * joints..(cf + 1) * joints)
            .map(|i| {
                let q = if aligned { sim.apply(p[i]) } else { p[i] };
                dist(q, g[i])
            })
            .sum()
    };
    Ok(PoseErrors::from_sums(
        clips,
        frames,
        joints,
        |cf| row_sum(cf, false),
        |cf| row_sum(cf, true),
    ))
}

/// MPJPE / PA-MPJPE over a split: `add` every batch, then read the means
/// (each clip weighs the same). Means of no clips are NaN.
#[derive(Clone, Debug, Default)]
pub struct PoseMetrics {
    clips: usize,
    sum_mpjpe: f64,
    sum_pa_mpjpe: f64,
    /// Per frame: (sum over clips of the frame's MPJPE, clips).
    frames: Vec<(f64, usize)>,
}

impl PoseMetrics {
    pub fn new() -> PoseMetrics {
        PoseMetrics::default()
    }

    /// Adds a batch on the device; returns the batch's errors.
    pub fn add(&mut self, pred: &Tensor, gt: &Tensor) -> Result<PoseErrors> {
        let e = pose_errors(pred, gt)?;
        self.add_errors(&e);
        Ok(e)
    }

    /// Adds a batch on the host; returns the batch's errors.
    pub fn add_host(&mut self, pred: &[f32], gt: &[f32], shape: &[usize]) -> Result<PoseErrors> {
        let e = pose_errors_host(pred, gt, shape)?;
        self.add_errors(&e);
        Ok(e)
    }

    pub fn add_errors(&mut self, e: &PoseErrors) {
        self.clips += e.clips;
        self.sum_mpjpe += e.mpjpe_cm.iter().sum::<f64>();
        self.sum_pa_mpjpe += e.pa_mpjpe_cm.iter().sum::<f64>();
        if self.frames.len() < e.frames {
            self.frames.resize(e.frames, (0.0, 0));
        }
        for (cf, v) in e.frame_mpjpe_cm.iter().enumerate() {
            let f = &mut self.frames[cf % e.frames];
            f.0 += v;
            f.1 += 1;
        }
    }

    pub fn clips(&self) -> usize {
        self.clips
    }

    pub fn mpjpe_cm(&self) -> f64 {
        self.sum_mpjpe / self.clips as f64
    }

    pub fn pa_mpjpe_cm(&self) -> f64 {
        self.sum_pa_mpjpe / self.clips as f64
    }

    /// MPJPE of each future frame over the clips seen (an error-vs-time curve).
    pub fn frame_mpjpe_cm(&self) -> Vec<f64> {
        self.frames.iter().map(|&(s, n)| s / n as f64).collect()
    }
}
