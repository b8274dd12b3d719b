//! Lookup-table predictors: the floor every trained method must beat.
//!
//! - `Global`: the train clips' mean trajectory and mean contact map, the
//!   same for every clip.
//! - `Action`: the mean over the train clips of the clip's action. The
//!   action is one word of the action text, which a linear probe recovers
//!   from the text features for every clip of the demo world (issue 10), so
//!   this uses nothing the models lack. An action without train clips (the
//!   action-level split) falls back to the global mean.
//! - `TextRidge`: the text prior of `text_prior` on its own: a ridge
//!   regression of the trajectory on the text features (λ by
//!   cross-validation over the train tasks), with the global mean contact
//!   map. It shows what a linear map of the text alone reaches.
//! - `Nearest`: nearest-neighbour retrieval (the alternative the paper
//!   discusses in §4.2): the trajectory and contacts of the train clip whose
//!   conditioning features are closest. The features are those a model gets
//!   in the setting: text and first image (hand or hand removed), and the
//!   goal image in the interpolation setting, each standardised per
//!   dimension on the train clips and each group scaled by 1/√width so that
//!   text and image weigh alike.
//!
//! The trajectory is the per-frame mean of the 70-dim vectors, the global
//! orientations first unwrapped around the train clips' mean rotation
//! (`orientation`): a mean of the stored vectors, which flip across θ = π,
//! was 20–27° off the mean rotation for two actions and scored PA-MPJPE
//! 0.83 cm on the demo world's val clips, against 0.64 unwrapped. The contact
//! logits are log(p / (1 − p)) of the per-vertex contact frequency, so a
//! vertex is predicted in contact where most train clips have it.

use std::collections::BTreeMap;

use crate::data::{ClipBatch, Dataset};
use crate::runtime::{shape_err, Result};

use super::{Conditioning, Predict, Prediction, Setting, Variant};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LookupKey {
    Global,
    Action,
    TextRidge,
    Nearest,
}

/// The predictor a lookup key names, fitted on `train_clips`.
pub fn fit(
    data: &Dataset,
    train_clips: &[u32],
    key: LookupKey,
) -> anyhow::Result<Box<dyn Predict>> {
    Ok(match key {
        LookupKey::Nearest => Box::new(NearestNeighbour::fit(data, train_clips)?),
        LookupKey::TextRidge => Box::new(TextRidge::fit(data, train_clips)?),
        _ => Box::new(MeanLookup::fit(data, train_clips, key)?),
    })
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

/// The clips' batch with the global orientations unwrapped around their
/// mean rotation, so that averages and regressions see one vector per
/// rotation.
fn unwrapped_batch(data: &Dataset, clips: &[u32]) -> ClipBatch {
    let mut batch = data.batch(clips);
    if batch.dims.pose != super::trajectory::DIM {
        return batch;
    }
    super::orientation::unwrap_around_mean_rotation(&mut batch.trajectory, batch.frames);
    batch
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
        let batch = unwrapped_batch(data, train_clips);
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
                LookupKey::Action => self.by_action.get(&l.action).unwrap_or(&self.global),
                _ => &self.global,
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

/// The text prior alone (see the module doc), in raw units.
pub struct TextRidge {
    prior: super::text_prior::TextPrior,
    global: Entry,
    frames: usize,
}

impl TextRidge {
    pub fn fit(data: &Dataset, train_clips: &[u32]) -> anyhow::Result<TextRidge> {
        if train_clips.is_empty() {
            anyhow::bail!(
                "the text ridge needs train clips, and the train part of {} is empty",
                data.dir.display()
            );
        }
        let batch = unwrapped_batch(data, train_clips);
        let all: Vec<usize> = (0..batch.len()).collect();
        Ok(TextRidge {
            prior: super::text_prior::TextPrior::fit(&batch),
            global: mean_entry(&batch, &all),
            frames: batch.frames,
        })
    }
}

impl Predict for TextRidge {
    fn predict(&mut self, batch: &ClipBatch, _cond: Conditioning) -> Result<Prediction> {
        if batch.frames != self.frames || batch.dims.text != self.prior.text_dim {
            return Err(shape_err(
                "text-ridge",
                format!(
                    "batch T = {}, text {}; the ridge's T = {}, text {}",
                    batch.frames, batch.dims.text, self.frames, self.prior.text_dim
                ),
            ));
        }
        let mut contact_logits = Vec::with_capacity(batch.len() * self.global.logits.len());
        for _ in 0..batch.len() {
            contact_logits.extend_from_slice(&self.global.logits);
        }
        Ok(Prediction {
            frames: batch.frames,
            trajectory: self.prior.predict(&batch.text_features),
            contact_logits,
        })
    }
}

/// Log-odds a retrieved 0/1 contact label is given as (p = 1e-4 or 1 − 1e-4).
const RETRIEVED_LOGIT: f32 = 9.21;

/// Nearest-neighbour retrieval by the conditioning features.
pub struct NearestNeighbour {
    train: ClipBatch,
    text: Standardizer,
    image: Standardizer,
    /// The train clips' keys per (setting, variant), built on first use.
    keys: BTreeMap<(Setting, Variant), Vec<Vec<f32>>>,
}

/// Per-dimension mean and 1/(std·√width) of one feature group.
struct Standardizer {
    mean: Vec<f32>,
    scale: Vec<f32>,
}

impl Standardizer {
    fn fit(rows: &[&[f32]]) -> Standardizer {
        let w = rows[0].len();
        let n = rows.len() as f64;
        let mut mean = vec![0.0f64; w];
        let mut sq = vec![0.0f64; w];
        for r in rows {
            for (k, &x) in r.iter().enumerate() {
                mean[k] += x as f64 / n;
                sq[k] += (x as f64) * (x as f64) / n;
            }
        }
        let root = (w as f64).sqrt();
        Standardizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            scale: mean
                .iter()
                .zip(&sq)
                .map(|(&m, &s)| (1.0 / ((s - m * m).max(0.0).sqrt().max(1e-6) * root)) as f32)
                .collect(),
        }
    }

    fn apply(&self, row: &[f32]) -> Vec<f32> {
        row.iter()
            .zip(self.mean.iter().zip(&self.scale))
            .map(|(&x, (&m, &s))| (x - m) * s)
            .collect()
    }
}

fn rows(v: &[f32], w: usize) -> Vec<&[f32]> {
    v.chunks_exact(w).collect()
}

fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl NearestNeighbour {
    pub fn fit(data: &Dataset, train_clips: &[u32]) -> anyhow::Result<NearestNeighbour> {
        if train_clips.is_empty() {
            anyhow::bail!(
                "nearest-neighbour retrieval needs train clips, and the train part of {} is empty",
                data.dir.display()
            );
        }
        let train = data.batch(train_clips);
        let d = train.dims;
        let text = Standardizer::fit(&rows(&train.text_features, d.text));
        // One standardiser for all image features (first, goal, with and
        // without the hand): the same feature extractor made them all.
        let mut images = rows(&train.image_features, d.image);
        images.extend(rows(&train.image_features_nohand, d.image));
        images.extend(rows(&train.goal_features, d.image));
        let image = Standardizer::fit(&images);
        Ok(NearestNeighbour {
            train,
            text,
            image,
            keys: BTreeMap::new(),
        })
    }

    /// The standardised features of clip `i` of `batch` under `cond`.
    fn key(&self, batch: &ClipBatch, i: usize, cond: Conditioning) -> Vec<f32> {
        let d = batch.dims;
        let pick = |with: &[f32], without: &[f32]| -> Vec<f32> {
            let src = if cond.variant == Variant::Hand {
                with
            } else {
                without
            };
            self.image.apply(&src[i * d.image..(i + 1) * d.image])
        };
        let mut k = self
            .text
            .apply(&batch.text_features[i * d.text..(i + 1) * d.text]);
        k.extend(pick(&batch.image_features, &batch.image_features_nohand));
        if cond.setting == Setting::Interp {
            k.extend(pick(&batch.goal_features, &batch.goal_features_nohand));
        }
        k
    }
}

impl Predict for NearestNeighbour {
    fn predict(&mut self, batch: &ClipBatch, cond: Conditioning) -> Result<Prediction> {
        let (t, d, v) = (
            self.train.frames,
            self.train.dims.pose,
            self.train.dims.vertices,
        );
        if batch.frames != t || batch.dims != self.train.dims {
            return Err(shape_err(
                "nn-retrieval",
                format!(
                    "batch T = {}, dims {:?}; the train clips have T = {t}, dims {:?}",
                    batch.frames, batch.dims, self.train.dims
                ),
            ));
        }
        let slot = (cond.setting, cond.variant);
        if !self.keys.contains_key(&slot) {
            let built = (0..self.train.len())
                .map(|j| self.key(&self.train, j, cond))
                .collect();
            self.keys.insert(slot, built);
        }
        let keys = &self.keys[&slot];
        let mut trajectory = Vec::with_capacity(batch.len() * t * d);
        let mut contact_logits = Vec::with_capacity(batch.len() * t * v);
        for i in 0..batch.len() {
            let q = self.key(batch, i, cond);
            let best = keys
                .iter()
                .enumerate()
                .map(|(j, k)| (squared_distance(&q, k), j))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, j)| j)
                .unwrap_or(0);
            trajectory.extend_from_slice(&self.train.trajectory[best * t * d..(best + 1) * t * d]);
            contact_logits.extend(
                self.train.contacts[best * t * v..(best + 1) * t * v]
                    .iter()
                    .map(|&c| {
                        if c > 0.5 {
                            RETRIEVED_LOGIT
                        } else {
                            -RETRIEVED_LOGIT
                        }
                    }),
            );
        }
        Ok(Prediction {
            frames: t,
            trajectory,
            contact_logits,
        })
    }
}
