//! The trajectory losses of InterCode, InterPred and HCTFormer (SPEC §4):
//! SmoothL1 over the 70 dims + 0.5·(SmoothL1 over the first 61 + over the
//! last 9) + 0.1·BCE-with-logits (pos_weight 5) on the contacts (+ 0.02·
//! commitment for InterCode, added by the model). The paper also names L1
//! terms on the translation and on the 6D rotation relative to the first
//! frame; they are here as weighted terms, weight 0 by default (= the
//! official code).
//!
//! - "translation": L1 between the predicted and true hand translation
//!   displacement from frame 0, (x_t − x_0) over `HAND_TRANS`.
//! - "rotation": L1 on the camera's 6D rotation relative to frame 0
//!   (`CAMERA_ROT6D`, relative by the layout's definition).
//!
//! The paper's L1 on the contact centroid needs the predicted mesh (MANO
//! forward per frame) and is not implemented.

use std::sync::Arc;

use crate::autograd::{elementwise as ag, loss, shape::slice, Var};
use crate::data::ClipBatch;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::trajectory::{CAMERA_ROT6D, DIM, HAND_DIMS, HAND_TRANS};

/// Weights of the loss terms (the defaults are the official code's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    pub pose: f32,
    pub pose_split: f32,
    pub contact: f32,
    pub contact_pos_weight: f32,
    pub commit: f32,
    pub translation: f32,
    pub rotation: f32,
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
            commit: 0.02,
            translation: 0.0,
            rotation: 0.0,
            smooth_l1_beta: 1.0,
        }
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
        Ok(Targets {
            trajectory: Tensor::from_slice(ctx, &batch.trajectory, &batch.trajectory_shape())?,
            contacts: Tensor::from_slice(ctx, &batch.contacts, &batch.contacts_shape())?,
        })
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
    use crate::ops::shape;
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
    terms.push(
        "contact",
        loss::bce_with_logits(logits, &target.contacts, w.contact_pos_weight)?,
        w.contact,
    );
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
    Ok(terms)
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
