//! The trajectory losses of InterCode, InterPred and HCTFormer (SPEC §4):
//! SmoothL1 over the 70 dims + 0.5·(SmoothL1 over the first 61 + over the
//! last 9) + 0.1·BCE-with-logits (pos_weight 5) on the contacts (+ 0.02·
//! commitment for InterCode, added by the model). The paper also names L1
//! terms on the contact centroid, the translation and the 6D rotation relative to the first
//! frame; they are here as weighted terms, weight 0 by default (= the
//! official code).
//!
//! - "contact": the BCE; `contact_unknown_frames` weighs the frames without
//!   a known contact (1, ours: all frames alike; 0: the official mask, which
//!   still divides by every element, as `torch.mean(loss * mask)` does).
//! - "translation": L1 between the predicted and true hand translation
//!   displacement from frame 0, (x_t − x_0) over `HAND_TRANS`.
//! - "rotation": L1 on the camera's 6D rotation relative to frame 0
//!   (`CAMERA_ROT6D`, relative by the layout's definition).
//!
//! - "centroid": L1 between the true contact point and the centroid of the
//!   predicted mesh's vertices that are in contact in the ground truth, over
//!   the frames that have contact (the predicted mesh comes from MANO skinning
//!   of the predicted pose, betas and translation, with gradients to all
//!   three). It skins with the bundled procedural hand, the one the synthetic
//!   world uses; it is computed only when its weight is not 0.
//! - "keypoints": L1 (metres) between the 21 keypoints of the skinned
//!   predicted and true trajectories, split coarse to fine into the clip's
//!   mean wrist, the wrist's path about it and the hand about the wrist
//!   (`keypoint_loss` says why): all frames in evaluation, a random
//!   `1/KEYPOINT_FRAME_FRACTION` of each clip's frames in a training step
//!   (`Targets::sample_keypoint_frames`). OUR CHOICE, weight 10 by default (`keypoints=0` is the official
//!   loss): a parameter loss weighs each of the 70 dims alike, while MPJPE is
//!   dominated by the global orientation and the translation, 6 of them.
//!   Measured on the seed-0 demo world (HCTFormer, 600 steps, val, forecast
//!   with hand): 5.32 → 3.38 cm MPJPE, 2.56 → 1.34 cm PA-MPJPE
//!   (docs/model-diagnosis.md).

use std::sync::{Arc, Mutex};

use crate::autograd::lbs::{keypoints21, ManoGradModel};
use crate::autograd::reduce::reshape;
use crate::autograd::shape::gather;
use crate::autograd::{elementwise as ag, loss, reduce as ag_reduce, shape::slice, Var};
use crate::data::ClipBatch;
use crate::ops::lbs::MANO_FINGERTIPS;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::trajectory::{BETAS, CAMERA_ROT6D, DIM, HAND_DIMS, HAND_TRANS, POSE};

/// Weights of the loss terms (the defaults are the official code's, but for
/// `keypoints`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    pub pose: f32,
    pub pose_split: f32,
    pub contact: f32,
    pub contact_pos_weight: f32,
    /// Weight of the frames without a known contact in the contact BCE, as
    /// `mean(bce · w_frame)` over all elements with `w_frame` 1 for a frame
    /// with contact: 1 (ours, the default: every frame counts alike) or 0
    /// (the official `vq_trainer.py`, `torch.mean(loss * known_mask)`).
    pub contact_unknown_frames: f32,
    pub commit: f32,
    pub translation: f32,
    pub rotation: f32,
    pub centroid: f32,
    /// L1 on the 21 skinned keypoints (metres): the error MPJPE measures.
    pub keypoints: f32,
    /// L1 on the keypoints after PA-MPJPE's per-clip similarity alignment
    /// (`keypoint_loss`): the trajectory's shape, whatever its placement.
    pub aligned_keypoints: f32,
    /// L1 on the frame-to-frame change of the (standardised) trajectory.
    pub velocity: f32,
    /// SmoothL1's beta (PyTorch's default 1).
    pub smooth_l1_beta: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            pose: 1.0,
            pose_split: 0.5,
            contact: 0.1,
            contact_pos_weight: 5.0,
            contact_unknown_frames: 1.0,
            commit: 0.02,
            translation: 0.0,
            rotation: 0.0,
            centroid: 0.0,
            keypoints: 10.0,
            aligned_keypoints: 0.0,
            velocity: 0.0,
            smooth_l1_beta: 1.0,
        }
    }
}

impl LossWeights {
    /// Sets the weight `name` (a field name: pose, pose_split, contact,
    /// contact_pos_weight, contact_unknown_frames, commit, translation,
    /// rotation, centroid,
    /// keypoints, aligned_keypoints, velocity, smooth_l1_beta) from
    /// "name=value".
    pub fn set(&mut self, assignment: &str) -> anyhow::Result<()> {
        let (name, value) = assignment.split_once('=').ok_or_else(|| {
            anyhow::anyhow!("loss weight {assignment:?} is not of the form name=value")
        })?;
        let value: f32 = value
            .trim()
            .parse()
            .map_err(|_| anyhow::anyhow!("loss weight {name}: {value:?} is not a number"))?;
        if !value.is_finite() || value < 0.0 {
            anyhow::bail!("loss weight {name} = {value} must be finite and >= 0");
        }
        let slot = match name.trim() {
            "pose" => &mut self.pose,
            "pose_split" => &mut self.pose_split,
            "contact" => &mut self.contact,
            "contact_pos_weight" => &mut self.contact_pos_weight,
            "contact_unknown_frames" => &mut self.contact_unknown_frames,
            "commit" => &mut self.commit,
            "translation" => &mut self.translation,
            "rotation" => &mut self.rotation,
            "centroid" => &mut self.centroid,
            "keypoints" => &mut self.keypoints,
            "aligned_keypoints" => &mut self.aligned_keypoints,
            "velocity" => &mut self.velocity,
            "smooth_l1_beta" => &mut self.smooth_l1_beta,
            other => anyhow::bail!(
                "unknown loss weight {other:?}: expected pose, pose_split, contact, \
                 contact_pos_weight, contact_unknown_frames, commit, translation, rotation, \
                 centroid, keypoints, aligned_keypoints, velocity or smooth_l1_beta"
            ),
        };
        *slot = value;
        Ok(())
    }
}

/// Named unweighted terms with their weights.
pub struct LossTerms {
    pub terms: Vec<(&'static str, Var, f32)>,
}

impl LossTerms {
    pub fn push(&mut self, name: &'static str, v: Var, weight: f32) {
        self.terms.push((name, v, weight));
    }

    /// Σ weight · term (terms of weight 0 are reported but add nothing).
    pub fn total(&self) -> Result<Var> {
        let mut total: Option<Var> = None;
        for (_, v, w) in &self.terms {
            if *w == 0.0 {
                continue;
            }
            let t = ag::scale(v, *w)?;
            total = Some(match total {
                None => t,
                Some(s) => ag::add(&s, &t)?,
            });
        }
        total.ok_or_else(|| shape_err("loss", "every loss weight is 0"))
    }
}

/// Targets of a batch on the device.
pub struct Targets {
    /// [B, T, 70]
    pub trajectory: Tensor,
    /// [B, T, 778]
    pub contacts: Tensor,
    /// [B·T, 1, 778]: per frame, the true contact labels divided by their
    /// count (zeros for frames without contact), so a batched matmul with
    /// the vertices gives each frame's contact centroid.
    pub centroid_weights: Tensor,
    /// [B·T, 1, 3]: the true contact points, zeros for frames without contact.
    pub contact_points: Tensor,
    /// Frames with contact in the batch.
    pub contact_frames: usize,
    /// Whether each frame [B·T] has a known contact (any vertex in contact).
    pub frame_known: Vec<bool>,
    /// [1, 1, 70] mean and std that map the (standardised) trajectory back
    /// to raw units for the centroid term's skinning (None: already raw).
    pub to_raw: Option<(Tensor, Tensor)>,
    /// The frames (the same for every clip) the keypoint term skins; None:
    /// all.
    pub keypoint_frames: Option<Vec<u32>>,
}

impl Targets {
    pub fn upload(ctx: &Arc<Context>, batch: &ClipBatch) -> Result<Targets> {
        if batch.dims.pose != DIM {
            return Err(shape_err(
                "loss targets",
                format!(
                    "trajectory has {} dims, the models need {DIM}",
                    batch.dims.pose
                ),
            ));
        }
        let v = batch.dims.vertices;
        let frames = batch.len() * batch.frames;
        let mut weights = batch.contacts.clone();
        let mut points = batch.contact_points.clone();
        let mut contact_frames = 0;
        let mut frame_known = vec![false; frames];
        for f in 0..frames {
            let row = &mut weights[f * v..(f + 1) * v];
            let n = row.iter().filter(|&&c| c > 0.5).count();
            frame_known[f] = n > 0;
            if n == 0 {
                points[f * 3..f * 3 + 3].fill(0.0);
                continue;
            }
            contact_frames += 1;
            row.iter_mut()
                .for_each(|c| *c = if *c > 0.5 { 1.0 / n as f32 } else { 0.0 });
        }
        Ok(Targets {
            trajectory: Tensor::from_slice(ctx, &batch.trajectory, &batch.trajectory_shape())?,
            contacts: Tensor::from_slice(ctx, &batch.contacts, &batch.contacts_shape())?,
            centroid_weights: Tensor::from_slice(ctx, &weights, &[frames, 1, v])?,
            contact_points: Tensor::from_slice(ctx, &points, &[frames, 1, 3])?,
            contact_frames,
            frame_known,
            to_raw: None,
            keypoint_frames: None,
        })
    }

    /// Draws the training step's keypoint frames: T / `KEYPOINT_FRAME_FRACTION`
    /// distinct frames (at least one), in increasing order.
    pub fn sample_keypoint_frames(&mut self, rng: &mut crate::nn::HostRng) {
        let t = self.trajectory.shape()[1];
        let k = (t / KEYPOINT_FRAME_FRACTION).max(1);
        let mut frames: Vec<u32> = (0..t as u32).collect();
        for i in 0..k {
            let j = i + (rng.next_u64() % (t - i) as u64) as usize;
            frames.swap(i, j);
        }
        let mut picked = frames[..k].to_vec();
        picked.sort_unstable();
        self.keypoint_frames = Some(picked);
    }

    /// The targets of a model that standardises with `norm`: `batch` has
    /// gone through `norm.batch` already (its trajectory is standardised);
    /// the centroid term maps predictions back with `norm`.
    pub fn standardized(
        ctx: &Arc<Context>,
        batch: &ClipBatch,
        norm: &super::normalizer::Normalizer,
    ) -> Result<Targets> {
        let mut t = Targets::upload(ctx, batch)?;
        let s = &norm.trajectory;
        t.to_raw = Some((
            Tensor::from_slice(ctx, &s.mean, &[1, 1, s.mean.len()])?,
            Tensor::from_slice(ctx, &s.std, &[1, 1, s.std.len()])?,
        ));
        Ok(t)
    }
}

/// BCE-with-logits over the contact logits [B, T, 778], the frames without
/// a known contact weighted by `w.contact_unknown_frames`: with N elements,
/// mean(bce · w_frame) = (N_known / N) · mean over the known frames +
/// w · (N_unknown / N) · mean over the others.
fn contact_bce(logits: &Var, target: &Targets, w: &LossWeights) -> Result<Var> {
    use crate::ops::shape;
    let all = || loss::bce_with_logits(logits, &target.contacts, w.contact_pos_weight);
    let frames = target.frame_known.len();
    if w.contact_unknown_frames == 1.0 || target.contact_frames == frames {
        return all();
    }
    let v = logits.shape()[2];
    let rows = reshape(logits, &[frames, v])?;
    let labels = target.contacts.reshape(&[frames, v])?;
    let part = |known: bool| -> Result<Option<Var>> {
        let pick: Vec<u32> = (0..frames as u32)
            .filter(|&f| target.frame_known[f as usize] == known)
            .collect();
        if pick.is_empty() {
            return Ok(None);
        }
        let x = gather(
            &rows,
            0,
            &Tensor::from_u32(logits.value.ctx(), &pick, &[pick.len()])?,
        )?;
        let y = shape::gather_host(&labels, 0, &pick, &[pick.len()])?;
        let share = pick.len() as f32 / frames as f32;
        Ok(Some(ag::scale(
            &loss::bce_with_logits(&x, &y, w.contact_pos_weight)?,
            share,
        )?))
    };
    let known = part(true)?;
    let unknown = if w.contact_unknown_frames > 0.0 {
        part(false)?
            .map(|u| ag::scale(&u, w.contact_unknown_frames))
            .transpose()?
    } else {
        None
    };
    match (known, unknown) {
        (Some(k), Some(u)) => ag::add(&k, &u),
        (Some(k), None) => Ok(k),
        (None, Some(u)) => Ok(u),
        // No frame counts: a zero term (zero gradient) of the right kind.
        (None, None) => ag::scale(&all()?, 0.0),
    }
}

fn displacement_var(x: &Var, dims: std::ops::Range<usize>) -> Result<Var> {
    let part = slice(x, 2, dims.start, dims.end)?;
    let first = slice(&part, 1, 0, 1)?;
    ag::sub(&part, &first)
}

fn displacement(x: &Tensor, dims: std::ops::Range<usize>) -> Result<Tensor> {
    use crate::ops::{elementwise as ew, shape};
    let part = shape::slice(x, 2, dims.start, dims.end)?;
    let first = shape::slice(&part, 1, 0, 1)?;
    ew::sub(&part, &first)
}

/// The trajectory and contact terms for predictions traj [B, T, 70] and
/// logits [B, T, 778].
pub fn trajectory_losses(
    traj: &Var,
    logits: &Var,
    target: &Targets,
    w: &LossWeights,
) -> Result<LossTerms> {
    use crate::ops::{elementwise as ew, shape};
    let beta = w.smooth_l1_beta;
    let tt = &target.trajectory;
    let mut terms = LossTerms { terms: Vec::new() };
    terms.push("pose", loss::smooth_l1(traj, tt, beta)?, w.pose);
    let hand = loss::smooth_l1(
        &slice(traj, 2, 0, HAND_DIMS)?,
        &shape::slice(tt, 2, 0, HAND_DIMS)?,
        beta,
    )?;
    let camera = loss::smooth_l1(
        &slice(traj, 2, HAND_DIMS, DIM)?,
        &shape::slice(tt, 2, HAND_DIMS, DIM)?,
        beta,
    )?;
    terms.push("pose_split", ag::add(&hand, &camera)?, w.pose_split);
    terms.push("contact", contact_bce(logits, target, w)?, w.contact);
    terms.push(
        "translation",
        loss::l1(
            &displacement_var(traj, HAND_TRANS)?,
            &displacement(tt, HAND_TRANS)?,
        )?,
        w.translation,
    );
    terms.push(
        "rotation",
        loss::l1(
            &slice(traj, 2, CAMERA_ROT6D.start, CAMERA_ROT6D.end)?,
            &shape::slice(tt, 2, CAMERA_ROT6D.start, CAMERA_ROT6D.end)?,
        )?,
        w.rotation,
    );
    if w.centroid != 0.0 && target.contact_frames > 0 {
        let skinned = skin(traj, target)?;
        terms.push("centroid", centroid_loss(&skinned, target)?, w.centroid);
    }
    if w.keypoints != 0.0 || w.aligned_keypoints != 0.0 {
        let (kp, aligned) = keypoint_loss(traj, target, w.aligned_keypoints != 0.0)?;
        terms.push("keypoints", kp, w.keypoints);
        if let Some(a) = aligned {
            terms.push("aligned_keypoints", a, w.aligned_keypoints);
        }
    }
    let t = traj.shape()[1];
    if w.velocity != 0.0 && t >= 2 {
        let step =
            |x: &Var| -> Result<Var> { ag::sub(&slice(x, 1, 1, t)?, &slice(x, 1, 0, t - 1)?) };
        let truth = ew::sub(&shape::slice(tt, 1, 1, t)?, &shape::slice(tt, 1, 0, t - 1)?)?;
        terms.push("velocity", loss::l1(&step(traj)?, &truth)?, w.velocity);
    }
    Ok(terms)
}

/// The bundled hand's skinning model on `ctx`, built once per context.
pub(crate) fn bundled_hand(ctx: &Arc<Context>) -> Result<Arc<ManoGradModel>> {
    static CACHE: Mutex<Vec<(usize, Arc<ManoGradModel>)>> = Mutex::new(Vec::new());
    let key = Arc::as_ptr(ctx) as usize;
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, m)) = cache.iter().find(|(k, _)| *k == key) {
        return Ok(m.clone());
    }
    let model = Arc::new(crate::mano::procedural::right_hand().model(ctx)?);
    let m = Arc::new(ManoGradModel::new(ctx, model)?);
    cache.push((key, m.clone()));
    Ok(m)
}

/// A training step skins a random 1/`KEYPOINT_FRAME_FRACTION` of the frames
/// for the keypoint term: a third of the cost, and the same objective in
/// expectation. A fixed subset would not do: every frame has its own query,
/// so frames outside it would learn nothing from the term (measured: frames
/// 0, 3, 6, ... only gave 5.14 cm val MPJPE against 3.38 for all frames).
pub const KEYPOINT_FRAME_FRACTION: usize = 3;

/// The keypoint term on `target.keypoint_frames` (all frames when None), in
/// metres, as three L1 terms, coarse to fine: the clip's mean wrist position
/// (placement), the wrist's path about that mean, and the 21 keypoints
/// relative to the wrist (the hand).
///
/// Why split: under L1 every coordinate pulls with the sign of its error
/// alone, so a coarse error that exceeds a finer one hides it. The placement
/// is off by ~3 cm, more than a rotation moves the joints or the path bends
/// within a clip. Left in one term, all joints share the placement's signs
/// and the finer pulls cancel. Measured on the seed-0 demo world
/// (docs/model-diagnosis.md): with absolute keypoints HCTFormer kept the hand
/// still through the "flip" clips' 150° turn; with the wrist as one term its
/// path jittered and over-reacted (PA-MPJPE 1.29 against the action mean's
/// 0.83 cm).
///
/// With `aligned`, also the L1 between the truth and the predicted keypoints
/// after the similarity transform that PA-MPJPE fits per clip (Umeyama over
/// the clip's picked frames × 21 joints), fitted on the host from this
/// step's values and held constant on the tape. For the least-squares
/// objective Umeyama minimises, the gradient through the optimal transform
/// is zero (it is a minimum), so holding it constant loses nothing there;
/// for the L1 used here it is the same direction to first order.
fn keypoint_loss(traj: &Var, target: &Targets, aligned: bool) -> Result<(Var, Option<Var>)> {
    use crate::autograd::shape::gather;
    let t = traj.shape()[1];
    let frames: Vec<u32> = match &target.keypoint_frames {
        Some(f) => f.clone(),
        None => (0..t as u32).collect(),
    };
    let idx = Tensor::from_u32(traj.value.ctx(), &frames, &[frames.len()])?;
    let picked = gather(traj, 1, &idx)?;
    let truth = crate::ops::shape::gather(&target.trajectory, 1, &idx)?;
    let (v, j) = skin(&picked, target)?;
    let kp = keypoints21(&v, &j, &MANO_FINGERTIPS)?;
    let kp_truth = skin_truth(&truth, target)?;
    let clips = traj.shape()[0];
    let wrist = slice(&kp, 1, 0, 1)?;
    let wrist_truth = crate::ops::shape::slice(&kp_truth, 1, 0, 1)?;
    let relative = ag::sub(&kp, &wrist)?;
    let relative_truth = crate::ops::elementwise::sub(&kp_truth, &wrist_truth)?;
    // [B·k, 1, 3] -> [B, k, 3]: each clip's picked frames in one row.
    let by_clip = [clips, frames.len(), 3];
    let wrist = ag_reduce::reshape(&wrist, &by_clip)?;
    let wrist_truth = wrist_truth.reshape(&by_clip)?;
    let placement = ag_reduce::mean(&wrist, 1, true)?;
    let placement_truth = crate::ops::reduce::mean(&wrist_truth, 1, true)?;
    let path = ag::sub(&wrist, &placement)?;
    let path_truth = crate::ops::elementwise::sub(&wrist_truth, &placement_truth)?;
    let coarse = ag::add(
        &loss::l1(&placement, &placement_truth)?,
        &loss::l1(&path, &path_truth)?,
    )?;
    let split = ag::add(&coarse, &loss::l1(&relative, &relative_truth)?)?;
    let aligned = if aligned {
        Some(aligned_keypoint_loss(&kp, &kp_truth, clips)?)
    } else {
        None
    };
    Ok((split, aligned))
}

/// L1 between `kp_truth` and `kp` [B·k, 21, 3] after each clip's Umeyama
/// similarity (see `keypoint_loss`).
fn aligned_keypoint_loss(kp: &Var, kp_truth: &Tensor, clips: usize) -> Result<Var> {
    use crate::autograd::matmul::matmul_var;
    use crate::ops::matmul::Activation;
    let per_clip = kp.value.numel() / 3 / clips.max(1);
    let pred = kp.value.to_vec()?;
    let truth = kp_truth.to_vec()?;
    let points = |v: &[f32], c: usize| -> Vec<[f64; 3]> {
        v[c * per_clip * 3..(c + 1) * per_clip * 3]
            .chunks_exact(3)
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
            .collect()
    };
    // Row vectors: aligned = p · (sR)ᵀ + t.
    let mut transposed = Vec::with_capacity(clips * 9);
    let mut shift = Vec::with_capacity(clips * 3);
    for c in 0..clips {
        let sim = crate::metrics::fit_similarity(&points(&pred, c), &points(&truth, c));
        for col in 0..3 {
            for row in 0..3 {
                transposed.push((sim.scale * sim.rotation[row][col]) as f32);
            }
        }
        shift.extend(sim.translation.map(|x| x as f32));
    }
    let ctx = kp.value.ctx();
    let tape = kp.tape();
    let sr_t = tape.constant(Tensor::from_slice(ctx, &transposed, &[clips, 3, 3])?);
    let t = tape.constant(Tensor::from_slice(ctx, &shift, &[clips, 1, 3])?);
    let rows = ag_reduce::reshape(kp, &[clips, per_clip, 3])?;
    let moved = matmul_var(&rows, &sr_t, None, false, false, Activation::None)?;
    let aligned = ag::add(&moved, &t)?;
    loss::l1(&aligned, &kp_truth.reshape(&[clips, per_clip, 3])?)
}

/// A (possibly standardised, see `Targets::to_raw`) trajectory [B, T, 70]
/// skinned on the tape: (vertices [B·T, 778, 3], joints [B·T, 16, 3]) in
/// metres.
fn skin(traj: &Var, target: &Targets) -> Result<(Var, Var)> {
    use crate::autograd::lbs::mano_lbs;
    use crate::autograd::reduce::reshape;
    let frames = traj.shape()[0] * traj.shape()[1];
    let tape = traj.tape();
    let raw = match &target.to_raw {
        Some((mean, std)) => ag::add(
            &ag::mul(traj, &tape.constant(std.clone()))?,
            &tape.constant(mean.clone()),
        )?,
        None => traj.clone(),
    };
    let rows = reshape(&raw, &[frames, DIM])?;
    let pose = slice(&rows, 1, POSE.start, POSE.end)?;
    let betas = slice(&rows, 1, BETAS.start, BETAS.end)?;
    let trans = slice(&rows, 1, HAND_TRANS.start, HAND_TRANS.end)?;
    let hand = bundled_hand(traj.value.ctx())?;
    mano_lbs(&hand, &pose, &betas, &trans)
}

/// The keypoints [B·T, 21, 3] (metres) of target trajectory values
/// `t` [B, T, 70] (standardised as `target`'s).
fn skin_truth(t: &Tensor, target: &Targets) -> Result<Tensor> {
    use crate::ops::{elementwise as ew, shape};
    let ctx = t.ctx();
    let frames = t.shape()[0] * t.shape()[1];
    // Back to raw units on the device (no readback on the training step).
    let raw = match &target.to_raw {
        Some((mean, std)) => ew::add(&ew::mul(t, std)?, mean)?,
        None => t.clone(),
    };
    let rows = raw.reshape(&[frames, DIM])?;
    let hand = bundled_hand(ctx)?;
    let out = crate::ops::lbs::lbs(
        &hand.model,
        &shape::slice(&rows, 1, POSE.start, POSE.end)?,
        &shape::slice(&rows, 1, BETAS.start, BETAS.end)?,
        &shape::slice(&rows, 1, HAND_TRANS.start, HAND_TRANS.end)?,
    )?;
    crate::ops::lbs::keypoints21(&out.vertices, &out.joints, &MANO_FINGERTIPS)
}

/// L1 between the true contact points and the predicted mesh's centroid of
/// the true contact vertices, averaged over the frames with contact.
fn centroid_loss(skinned: &(Var, Var), target: &Targets) -> Result<Var> {
    use crate::autograd::matmul::matmul_var;
    use crate::ops::matmul::Activation;
    let frames = target.centroid_weights.shape()[0];
    let vertices = &skinned.0;
    let tape = vertices.tape();
    let weights = tape.constant(target.centroid_weights.clone());
    // [N, 1, 778] x [N, 778, 3] -> [N, 1, 3]; zero rows for frames without contact.
    let centroid = matmul_var(&weights, vertices, None, false, false, Activation::None)?;
    let l1 = loss::l1(&centroid, &target.contact_points)?;
    // l1 averages over all frames; rescale to the frames with contact.
    ag::scale(&l1, frames as f32 / target.contact_frames as f32)
}

/// Reads every term and the total back in one transfer; returns (total,
/// unweighted terms by name).
pub fn read_terms(terms: &LossTerms, total: &Var) -> Result<(f32, Vec<(String, f32)>)> {
    let mut all: Vec<&Tensor> = vec![&total.value];
    all.extend(terms.terms.iter().map(|(_, v, _)| &v.value));
    let flat: Vec<Tensor> = all.iter().map(|t| t.reshape(&[1])).collect::<Result<_>>()?;
    let refs: Vec<&Tensor> = flat.iter().collect();
    let values = crate::ops::shape::concat(&refs, 0)?.to_vec()?;
    let named = terms
        .terms
        .iter()
        .zip(&values[1..])
        .map(|((n, _, _), &v)| (n.to_string(), v))
        .collect();
    Ok((values[0], named))
}
