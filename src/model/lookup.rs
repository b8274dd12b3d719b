//! Lookup-table predictors: the floor every trained method must beat.
//!
//! - `Global`: the train clips' mean trajectory and mean contact map, the
//!   same for every clip.
//! - `Action`: the mean over the train clips of the clip's action. The
//!   action is one word of the action text, which a linear probe recovers
//!   from the text features for every clip of the demo world (issue 10), so
//!   this uses nothing the models lack. An action without train clips (the
//!   action-level split) falls back to the global mean.
//!
//! The trajectory is the per-frame mean of the raw 70-dim vectors (axis-angle
//! averaged as vectors, like a regressor's conditional mean); the contact
//! logits are log(p / (1 − p)) of the per-vertex contact frequency, so a
//! vertex is predicted in contact where most train clips have it.

use std::collections::BTreeMap;

use crate::data::{ClipBatch, Dataset};
use crate::runtime::{shape_err, Result};

use super::{Conditioning, Predict, Prediction};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LookupKey {
    Global,
    Action,
}

/// Mean trajectory [T·70] and contact logits [T·V] of one group of clips.
#[derive(Clone, Debug)]
struct Entry {
    trajectory: Vec<f32>,
    logits: Vec<f32>,
}

pub struct MeanLookup {
    pub key: LookupKey,
    frames: usize,
    global: Entry,
    by_action: BTreeMap<u32, Entry>,
}

fn mean_entry(batch: &ClipBatch, rows: &[usize]) -> Entry {
    let (t, d, v) = (batch.frames, batch.dims.pose, batch.dims.vertices);
    let mut traj = vec![0.0f64; t * d];
    let mut freq = vec![0.0f64; t * v];
    for &r in rows {
        for (a, &x) in traj
            .iter_mut()
            .zip(&batch.trajectory[r * t * d..(r + 1) * t * d])
        {
            *a += x as f64;
        }
        for (a, &x) in freq
            .iter_mut()
            .zip(&batch.contacts[r * t * v..(r + 1) * t * v])
        {
            *a += (x > 0.5) as u8 as f64;
        }
    }
    let n = rows.len().max(1) as f64;
    Entry {
        trajectory: traj.iter().map(|&x| (x / n) as f32).collect(),
        logits: freq
            .iter()
            .map(|&c| {
                let p = (c / n).clamp(1e-4, 1.0 - 1e-4);
                (p / (1.0 - p)).ln() as f32
            })
            .collect(),
    }
}

impl MeanLookup {
    /// The tables of `train_clips` of `data`.
    pub fn fit(data: &Dataset, train_clips: &[u32], key: LookupKey) -> anyhow::Result<MeanLookup> {
        if train_clips.is_empty() {
            anyhow::bail!(
                "the lookup predictor needs train clips, and the train part of {} is empty",
                data.dir.display()
            );
        }
        let batch = data.batch(train_clips);
        let all: Vec<usize> = (0..batch.len()).collect();
        let mut groups: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
        for (i, l) in batch.labels.iter().enumerate() {
            groups.entry(l.action).or_default().push(i);
        }
        Ok(MeanLookup {
            key,
            frames: batch.frames,
            global: mean_entry(&batch, &all),
            by_action: groups
                .iter()
                .map(|(&a, rows)| (a, mean_entry(&batch, rows)))
                .collect(),
        })
    }
}

impl Predict for MeanLookup {
    fn predict(&mut self, batch: &ClipBatch, _cond: Conditioning) -> Result<Prediction> {
        if batch.frames != self.frames {
            return Err(shape_err(
                "lookup",
                format!(
                    "batch T = {}, the table's T = {}",
                    batch.frames, self.frames
                ),
            ));
        }
        let mut trajectory = Vec::new();
        let mut contact_logits = Vec::new();
        for l in &batch.labels {
            let e = match self.key {
                LookupKey::Global => &self.global,
                LookupKey::Action => self.by_action.get(&l.action).unwrap_or(&self.global),
            };
            trajectory.extend_from_slice(&e.trajectory);
            contact_logits.extend_from_slice(&e.logits);
        }
        Ok(Prediction {
            frames: batch.frames,
            trajectory,
            contact_logits,
        })
    }
}
