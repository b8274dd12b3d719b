//! The Indexer's one-token conditioning memory: the clip's [text, image,
//! goal (or the learned `goal_unknown`), contact-module features of the
//! first contact point, the point] → `input_mlp` Linear(→2W) ReLU
//! Linear(→W) ReLU → memory [B, 1, W].

use std::sync::Arc;

use crate::autograd::{reduce::reshape, Tape, Var};
use crate::data::{ClipBatch, FeatureDims};
use crate::nn::{Bound, HostRng, Mlp, ParamStore};
use crate::runtime::{shape_err, Context, Result};

use super::contact_module::{ContactModule, ContactUnknown, ContactVolume, GridRange};
use super::inputs::{clip_input_width, Choices, ClipInputs, GoalInput};

pub struct ClipEncoder {
    contact: ContactModule,
    input_mlp: Mlp,
    width: usize,
    /// Where the interpolation setting's goal image goes.
    pub goal_input: GoalInput,
}

impl ClipEncoder {
    /// Registers `contact_module.*`, `goal_unknown` and `input_mlp.*` in
    /// `store`, in that order (the initialisation draws follow it).
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        dims: &FeatureDims,
        range: GridRange,
        contact: (ContactUnknown, ContactVolume),
        width: usize,
    ) -> Result<ClipEncoder> {
        let contact = ContactModule::new(ctx, store, rng, "contact_module", range, contact)?;
        store.add_learned(ctx, rng, "goal_unknown", &[dims.image], 0.1)?;
        let input_mlp = Mlp::new(
            ctx,
            store,
            rng,
            "input_mlp",
            &[clip_input_width(dims), 2 * width, width],
            true,
        )?;
        Ok(ClipEncoder {
            contact,
            input_mlp,
            width,
            goal_input: GoalInput::Slot,
        })
    }

    /// The memory [B, 1, W] of `batch` under the per-sample `choices`.
    pub fn forward(
        &self,
        store: &ParamStore,
        p: &Bound,
        tape: &Tape,
        batch: &ClipBatch,
        choices: &Choices,
    ) -> Result<Var> {
        let inputs = ClipInputs::build(
            store,
            p,
            tape,
            batch,
            choices,
            &self.contact,
            "goal_unknown",
            self.goal_input,
        )?;
        let memory = self.input_mlp.forward(p, &inputs.concat_all()?)?;
        reshape(&memory, &[batch.len(), 1, self.width])
    }
}

/// `batch` has the model's T and feature dims and at least one clip.
pub fn check_batch(
    model: &str,
    batch: &ClipBatch,
    frames: usize,
    dims: &FeatureDims,
) -> Result<()> {
    if batch.frames != frames || batch.dims != *dims || batch.is_empty() {
        return Err(shape_err(
            model,
            format!(
                "batch of {} clips, T = {}, dims {:?}; the model has T = {frames} and dims {dims:?}",
                batch.len(),
                batch.frames,
                batch.dims,
            ),
        ));
    }
    Ok(())
}
