//! Per-dimension standardisation of a model's inputs and targets, fitted on
//! the train clips and stored (frozen) in the model's ParamStore, so a
//! checkpoint carries the statistics it was trained with.
//!
//! Why (issue 10's diagnosis, measured on the seed-0 demo world): the text
//! features are unit vectors (per-dimension std 0.037) while the image
//! features are tanh outputs (std 0.32), so behind one Linear the text — the
//! only input that names the action — starts 9× weaker and, under AdamW's
//! per-weight step, also moves 9× more slowly in the output. On the target
//! side, the hand translation (std 0.066 m) and the camera terms (0.009 m,
//! 0.02) weigh next to nothing against the global orientation (std 1.39 rad)
//! in a raw SmoothL1, though MPJPE is mostly placement.
//!
//! OUR CHOICE (the official code sets its mean/std to 0 and 1, i.e. no
//! standardisation): `NormOptions` turns either side on or off; off stores
//! the identity (mean 0, std 1), so every checkpoint has the same tensors.
//!
//! Stored tensors: `norm.{trajectory,text,image}.{mean,std}` (`[70]`, `[512]`,
//! `[768]`). One image statistic serves all four image variants (first and
//! goal, with and without the hand), fitted on the first-frame features with
//! the hand, so the variants stay comparable to each other.

use std::sync::Arc;

use crate::data::{ClipBatch, Dataset, FeatureDims};
use crate::nn::ParamStore;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::{orientation, trajectory};

/// Which sides a model standardises.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormOptions {
    /// Text and image features.
    pub inputs: bool,
    /// The 70-dim trajectory (the models predict standardised values; the
    /// loss is taken there and predictions are mapped back). Includes the
    /// unwrapping of the global orientations (`orientation`).
    pub targets: bool,
    /// The prior added to the trajectory output (`text_prior`: a linear
    /// map of the text fitted on the train clips), so the network learns
    /// the residual.
    pub text_prior: super::text_prior::PriorKind,
}

impl Default for NormOptions {
    /// Both sides and the action prior: the measured fixes of issue 10.
    fn default() -> Self {
        NormOptions {
            inputs: true,
            targets: true,
            text_prior: super::text_prior::PriorKind::Action,
        }
    }
}

impl NormOptions {
    pub const NONE: NormOptions = NormOptions {
        inputs: false,
        targets: false,
        text_prior: super::text_prior::PriorKind::Off,
    };

    /// "none", "inputs", "targets" or "all" (the text prior stays off;
    /// `--text-prior` sets it).
    pub fn parse(s: &str) -> anyhow::Result<NormOptions> {
        let (inputs, targets) = match s {
            "none" => (false, false),
            "inputs" => (true, false),
            "targets" => (false, true),
            "all" => (true, true),
            other => anyhow::bail!(
                "unknown --normalize {other:?}: expected none, inputs, targets or all"
            ),
        };
        Ok(NormOptions {
            inputs,
            targets,
            text_prior: super::text_prior::PriorKind::Off,
        })
    }

    /// The `--normalize` name of the standardisation sides.
    pub fn name(self) -> &'static str {
        match (self.inputs, self.targets) {
            (false, false) => "none",
            (true, false) => "inputs",
            (false, true) => "targets",
            (true, true) => "all",
        }
    }
}

/// x ↦ (x − mean) / std per dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct Standardize {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Dimensions whose spread is below this are only centred (a constant
/// dimension would otherwise blow up to noise).
const MIN_STD: f32 = 1e-4;

impl Standardize {
    pub fn identity(dim: usize) -> Standardize {
        Standardize {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Mean and std over the rows of `rows` (width `dim`), f64 sums.
    pub fn fit(rows: &[f32], dim: usize) -> Standardize {
        let n = (rows.len() / dim).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for row in rows.chunks_exact(dim) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; dim];
        for row in rows.chunks_exact(dim) {
            for ((v, &x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (x as f64 - m).powi(2);
            }
        }
        Standardize {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var
                .iter()
                .map(|&v| {
                    let s = (v / n).sqrt() as f32;
                    if s < MIN_STD {
                        1.0
                    } else {
                        s
                    }
                })
                .collect(),
        }
    }

    pub fn apply(&self, rows: &mut [f32]) {
        let d = self.mean.len();
        for row in rows.chunks_exact_mut(d) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
    }

    pub fn invert(&self, rows: &mut [f32]) {
        let d = self.mean.len();
        for row in rows.chunks_exact_mut(d) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = *x * s + m;
            }
        }
    }
}

/// The trajectory statistics of the train rows, the orientations unwrapped
/// first around their mean rotation, then again around the mean vector that
/// `Normalizer::batch` will use as its reference, so that fitting and use
/// pick the same representatives (up to frames right at the cut).
fn fit_trajectory(rows: &[f32], frames: usize, dim: usize) -> Standardize {
    if dim != trajectory::DIM {
        return Standardize::fit(rows, dim);
    }
    let mut unwrapped = rows.to_vec();
    orientation::unwrap_around_mean_rotation(&mut unwrapped, frames);
    let first = Standardize::fit(&unwrapped, dim);
    let mut unwrapped = rows.to_vec();
    orientation::unwrap_orientations(&mut unwrapped, frames, orientation_part(&first.mean));
    Standardize::fit(&unwrapped, dim)
}

/// The global orientation's entries of a trajectory vector.
fn orientation_part(v: &[f32]) -> [f32; 3] {
    let o = &v[trajectory::GLOBAL_ORIENT];
    [o[0], o[1], o[2]]
}

/// The three statistics of a model.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub trajectory: Standardize,
    pub text: Standardize,
    pub image: Standardize,
}

const PARTS: [&str; 3] = ["trajectory", "text", "image"];

impl Normalizer {
    pub fn identity(dims: &FeatureDims) -> Normalizer {
        Normalizer {
            trajectory: Standardize::identity(dims.pose),
            text: Standardize::identity(dims.text),
            image: Standardize::identity(dims.image),
        }
    }

    /// Fitted on `train_clips` of `data` for the sides `opts` names
    /// (identity for the others).
    pub fn fit(data: &Dataset, train_clips: &[u32], opts: NormOptions) -> Normalizer {
        let dims = data.dims();
        let mut n = Normalizer::identity(&dims);
        if train_clips.is_empty() {
            return n;
        }
        let batch = data.batch(train_clips);
        if opts.targets {
            n.trajectory = fit_trajectory(&batch.trajectory, batch.frames, dims.pose);
        }
        if opts.inputs {
            n.text = Standardize::fit(&batch.text_features, dims.text);
            n.image = Standardize::fit(&batch.image_features, dims.image);
        }
        n
    }

    fn parts(&self) -> [&Standardize; 3] {
        [&self.trajectory, &self.text, &self.image]
    }

    /// Registers the frozen `norm.*` tensors in `store`.
    pub fn register(&self, ctx: &Arc<Context>, store: &mut ParamStore) -> Result<()> {
        for (name, s) in PARTS.iter().zip(self.parts()) {
            for (what, v) in [("mean", &s.mean), ("std", &s.std)] {
                let key = format!("norm.{name}.{what}");
                store.add_host(ctx, &key, v, &[v.len()])?;
                store.frozen.insert(key);
            }
        }
        Ok(())
    }

    /// Replaces the registered `norm.*` tensors (a model built with the
    /// identity, then given the train statistics).
    pub fn store_into(&self, store: &mut ParamStore) -> Result<()> {
        for (name, s) in PARTS.iter().zip(self.parts()) {
            for (what, v) in [("mean", &s.mean), ("std", &s.std)] {
                let key = format!("norm.{name}.{what}");
                let old = store.get(&key)?;
                if old.numel() != v.len() {
                    return Err(shape_err(
                        "normalizer",
                        format!(
                            "{key} has {} values, the model's is {}",
                            v.len(),
                            old.numel()
                        ),
                    ));
                }
                let t = Tensor::from_slice(old.ctx(), v, &[v.len()])?;
                store.tensors.insert(key, t);
            }
        }
        Ok(())
    }

    /// The statistics stored in `store` (a checkpoint may have replaced
    /// them); a non-finite or non-positive std is an error naming it.
    pub fn read(store: &ParamStore) -> Result<Normalizer> {
        let names: Vec<String> = PARTS
            .iter()
            .flat_map(|n| ["mean", "std"].map(|w| format!("norm.{n}.{w}")))
            .collect();
        let tensors = names
            .iter()
            .map(|n| store.get(n))
            .collect::<Result<Vec<_>>>()?;
        // A loaded model's host copies, else one transfer for all six
        // tensors (this runs on every training step).
        let flat = if names.iter().all(|n| store.has_host_copy(n)) {
            names
                .iter()
                .map(|n| store.read(n))
                .collect::<Result<Vec<_>>>()?
                .concat()
        } else {
            crate::ops::shape::concat(&tensors, 0)?.to_vec()?
        };
        let mut rest = flat.as_slice();
        let mut out = Vec::new();
        for (name, pair) in PARTS.iter().zip(tensors.chunks_exact(2)) {
            let (mean, tail) = rest.split_at(pair[0].numel());
            let (std, tail) = tail.split_at(pair[1].numel());
            rest = tail;
            if let Some(i) = (0..std.len()).find(|&i| !(std[i] > 0.0 && std[i].is_finite())) {
                return Err(shape_err(
                    "normalizer",
                    format!("norm.{name}.std[{i}] = {} is not a positive number", std[i]),
                ));
            }
            if let Some(i) = mean.iter().position(|m| !m.is_finite()) {
                return Err(shape_err(
                    "normalizer",
                    format!("norm.{name}.mean[{i}] = {} is not finite", mean[i]),
                ));
            }
            out.push(Standardize {
                mean: mean.to_vec(),
                std: std.to_vec(),
            });
        }
        let image = out.pop().unwrap();
        let text = out.pop().unwrap();
        let trajectory = out.pop().unwrap();
        Ok(Normalizer {
            trajectory,
            text,
            image,
        })
    }

    /// A copy of `batch` with standardised features and trajectory (the
    /// contacts and the metric contact points are left as they are).
    pub fn batch(&self, batch: &ClipBatch) -> ClipBatch {
        let mut b = batch.clone();
        if b.raw_trajectory.is_none() {
            b.raw_trajectory = Some(batch.trajectory.clone());
        }
        if let Some(reference) = self.orientation_reference() {
            orientation::unwrap_orientations(&mut b.trajectory, b.frames, reference);
        }
        self.trajectory.apply(&mut b.trajectory);
        self.text.apply(&mut b.text_features);
        for f in [
            &mut b.image_features,
            &mut b.image_features_nohand,
            &mut b.goal_features,
            &mut b.goal_features_nohand,
            &mut b.frame_features,
        ] {
            self.image.apply(f);
        }
        b
    }

    /// Where the targets are standardised, the global orientations a model
    /// sees are unwrapped (`orientation`) around the stored mean's
    /// orientation part: no extra tensor, so older checkpoints still load,
    /// and the identity statistics (`--normalize none|inputs`, the official
    /// setting) leave the stored vectors as they are.
    pub fn orientation_reference(&self) -> Option<[f32; 3]> {
        let m = &self.trajectory.mean;
        (m.len() == trajectory::DIM && m[trajectory::GLOBAL_ORIENT].iter().any(|&x| x != 0.0))
            .then(|| orientation_part(m))
    }

    /// Maps a predicted standardised trajectory [.., 70] back to raw units.
    /// Global orientations come back in the data's convention (angle ≤ π;
    /// the same rotations the model predicted).
    pub fn trajectory_to_raw(&self, traj: &mut [f32]) {
        self.trajectory.invert(traj);
        if self.orientation_reference().is_some() {
            for frame in traj.chunks_exact_mut(trajectory::DIM) {
                let c = orientation::nearest_representative(orientation_part(frame), [0.0; 3]);
                frame[trajectory::GLOBAL_ORIENT].copy_from_slice(&c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_apply_invert_round_trip() {
        let rows = vec![1.0, 10.0, 5.0, 3.0, 10.0, 7.0];
        let s = Standardize::fit(&rows, 3);
        assert_eq!(s.mean, vec![2.0, 10.0, 6.0]);
        assert_eq!(s.std, vec![1.0, 1.0, 1.0]); // the constant column is only centred
        let mut x = rows.clone();
        s.apply(&mut x);
        assert_eq!(x, vec![-1.0, 0.0, -1.0, 1.0, 0.0, 1.0]);
        s.invert(&mut x);
        assert_eq!(x, rows);
    }

    #[test]
    fn standardised_targets_see_one_vector_per_rotation() {
        // Two one-frame clips, 175° and 185° about y (stored as ±175°): the
        // statistics are fitted on the unwrapped vectors (std 5°, not 175°),
        // and the reference the batch unwraps around is their mean, 180°.
        let d = trajectory::DIM;
        let mut rows = vec![0.0f32; 2 * d];
        rows[1] = 175.0f32.to_radians();
        rows[d + 1] = -175.0f32.to_radians();
        let s = fit_trajectory(&rows, 1, d);
        assert!(
            (s.std[1] - 5.0f32.to_radians()).abs() < 1e-4,
            "{}",
            s.std[1]
        );
        let n = Normalizer {
            trajectory: s,
            text: Standardize::identity(4),
            image: Standardize::identity(4),
        };
        let r = n.orientation_reference().unwrap();
        assert!((r[1].abs() - std::f32::consts::PI).abs() < 1e-4, "{r:?}");
        // With identity statistics (targets not standardised) nothing moves.
        let identity = Normalizer {
            trajectory: Standardize::identity(d),
            ..n.clone()
        };
        assert_eq!(identity.orientation_reference(), None);
        // Standardised and mapped back, the vectors are the stored ones.
        let batch_rows = rows.clone();
        let mut x = batch_rows.clone();
        orientation::unwrap_orientations(&mut x, 1, r);
        n.trajectory.apply(&mut x);
        n.trajectory_to_raw(&mut x);
        for (a, b) in x.iter().zip(&batch_rows) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn options_parse() {
        let all = NormOptions::parse("all").unwrap();
        let default = NormOptions::default();
        assert_eq!((all.inputs, all.targets), (default.inputs, default.targets));
        assert_eq!(NormOptions::parse("none").unwrap(), NormOptions::NONE);
        assert!(NormOptions::parse("both").is_err());
        for s in ["none", "inputs", "targets", "all"] {
            assert_eq!(NormOptions::parse(s).unwrap().name(), s);
        }
    }
}
