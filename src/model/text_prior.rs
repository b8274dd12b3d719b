//! The text prior: a linear map of the action text's features onto the whole
//! trajectory [T, 70], fitted in closed form on the train clips and added,
//! frozen, to a model's output, so the network learns the residual.
//!
//! Why (issue 10's diagnosis, seed-0 demo world, task split): the text names
//! the task (action + object), and a task has 2.5 train clips on average. The
//! networks first fit each task's few clips, and that does not carry over to
//! held-out tasks: HCTFormer at 1500 steps scored PA-MPJPE 0.81 cm on the
//! train clips but 1.13 on val, against 0.83 for the per-action train mean
//! (figures from before the orientation unwrap of `orientation`, which
//! moved that floor to 0.64).
//!
//! Two priors (`PriorKind`):
//! - `Action`: a ridge regression of the train mean trajectory of the clip's
//!   action on the text. The text names the verb linearly (a probe reads the
//!   action from it for every clip), so this reproduces the per-action mean
//!   for held-out tasks (val: 0.0035 from it, in standardised units). With it
//!   HCTFormer went from 3.34 / 1.25 to 3.38 / 0.99 cm (val MPJPE / PA-MPJPE,
//!   600 steps; docs/model-diagnosis.md item 16).
//! - `Ridge`: a ridge regression of the clip's own trajectory on the text.
//!   It fits each task's object words to its few clips: val error 0.59 of the
//!   variance against the action mean's 0.55, and PA-MPJPE 1.48 alone.
//!
//! OUR CHOICE (not in the official code, which has no such term), the
//! default: `--text-prior action` (`PriorKind::Action`). `ridge` regresses
//! the clip's own trajectory instead, and `off` stores a zero prior, the
//! official model.
//!
//! λ is picked by 5-fold cross-validation over the train tasks (clips with
//! the same text stay in one fold, so the folds test held-out tasks as the
//! task split does); val and test clips are never seen.
//!
//! Stored tensors (frozen): `prior.weight` [text, T·70] and `prior.bias`
//! [T·70], both in the units the model sees: its standardised text in, its
//! standardised trajectory out.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::autograd::{elementwise as ag, Tape, Var};
use crate::data::ClipBatch;
use crate::nn::ParamStore;
use crate::ops::elementwise as ew;
use crate::runtime::{shape_err, Context, Result, Tensor};

use super::normalizer::Standardize;

pub const WEIGHT: &str = "prior.weight";
pub const BIAS: &str = "prior.bias";

/// The ridge strengths tried, in units of a standardised text feature.
pub const LAMBDAS: [f64; 11] = [
    0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0,
];
const FOLDS: usize = 5;
/// Fewer distinct train texts than this give the zero prior (`TextPrior::fit`).
pub const MIN_TEXTS: usize = 2 * FOLDS;

/// Which prior a model starts its trajectories at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PriorKind {
    /// None: the official models.
    Off,
    /// A ridge regression of the clip's trajectory on its text.
    Ridge,
    /// A ridge regression of the train mean of the clip's action on its
    /// text (`TextPrior::fit_action_means`).
    Action,
}

impl PriorKind {
    pub fn parse(s: &str) -> anyhow::Result<PriorKind> {
        Ok(match s {
            "off" => PriorKind::Off,
            "ridge" => PriorKind::Ridge,
            "action" => PriorKind::Action,
            other => anyhow::bail!("unknown --text-prior {other:?}: expected off, ridge or action"),
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            PriorKind::Off => "off",
            PriorKind::Ridge => "ridge",
            PriorKind::Action => "action",
        }
    }

    /// The prior of this kind fitted on `batch`; `None` for `Off`.
    pub fn fit(self, batch: &ClipBatch) -> Option<TextPrior> {
        match self {
            PriorKind::Off => None,
            PriorKind::Ridge => Some(TextPrior::fit(batch)),
            PriorKind::Action => Some(TextPrior::fit_action_means(batch)),
        }
    }
}

/// A fitted prior: y ≈ x · weight + bias for a text row x.
#[derive(Clone, Debug, PartialEq)]
pub struct TextPrior {
    pub text_dim: usize,
    /// T · pose.
    pub out_dim: usize,
    /// [text_dim, out_dim], row-major.
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    /// The λ cross-validation picked (0 for the zero prior).
    pub lambda: f64,
    /// Cross-validated error per λ of `LAMBDAS` (mean over the outputs of
    /// the squared error over that output's variance; 1.0 is the mean).
    pub cv_error: Vec<f64>,
}

impl TextPrior {
    pub fn zero(text_dim: usize, out_dim: usize) -> TextPrior {
        TextPrior {
            text_dim,
            out_dim,
            weight: vec![0.0; text_dim * out_dim],
            bias: vec![0.0; out_dim],
            lambda: 0.0,
            cv_error: Vec::new(),
        }
    }

    /// Registers the zero prior in `store` (frozen).
    pub fn register(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        text_dim: usize,
        out_dim: usize,
    ) -> Result<()> {
        let z = TextPrior::zero(text_dim, out_dim);
        store.add_host(ctx, WEIGHT, &z.weight, &[text_dim, out_dim])?;
        store.add_host(ctx, BIAS, &z.bias, &[out_dim])?;
        store.frozen.insert(WEIGHT.into());
        store.frozen.insert(BIAS.into());
        Ok(())
    }

    /// Replaces the stored prior of a model that has one; a store without
    /// `prior.weight` (the Indexer predicts codes, not trajectories) is left
    /// alone. A shape that differs from the model's is an error naming it.
    pub fn store_into(&self, store: &mut ParamStore) -> Result<()> {
        let Ok(old) = store.get(WEIGHT) else {
            return Ok(());
        };
        if old.shape() != [self.text_dim, self.out_dim] {
            return Err(shape_err(
                "text prior",
                format!(
                    "{WEIGHT} is {:?} in the model, the fitted prior is [{}, {}]",
                    old.shape(),
                    self.text_dim,
                    self.out_dim
                ),
            ));
        }
        let ctx = old.ctx().clone();
        let w = Tensor::from_slice(&ctx, &self.weight, &[self.text_dim, self.out_dim])?;
        let b = Tensor::from_slice(&ctx, &self.bias, &[self.out_dim])?;
        store.tensors.insert(WEIGHT.into(), w);
        store.tensors.insert(BIAS.into(), b);
        Ok(())
    }

    /// Fits the prior on the rows of `batch` (text [B, text] → trajectory
    /// [B, T·pose], in whatever units the batch holds), λ by grouped
    /// cross-validation. Fewer than `MIN_TEXTS` distinct texts are too few
    /// tasks to regress on or to cross-validate: they give the zero prior,
    /// so the model is the official one.
    pub fn fit(batch: &ClipBatch) -> TextPrior {
        let (dx, dy) = (batch.dims.text, batch.frames * batch.dims.pose);
        let groups = Groups::of(batch);
        let mut prior = TextPrior::zero(dx, dy);
        let g = groups.count.len();
        if g < MIN_TEXTS {
            return prior;
        }
        // λ is scored on at most 8 frames: the outputs are smooth in time,
        // and the score's cost grows with their number.
        let step = batch.frames.div_ceil(8);
        let scored: Vec<usize> = (0..batch.frames)
            .step_by(step)
            .flat_map(|t| t * batch.dims.pose..(t + 1) * batch.dims.pose)
            .collect();
        let fold_of: Vec<usize> = (0..g).map(|i| fold(i, FOLDS)).collect();
        let mut cv_error = vec![0.0f64; LAMBDAS.len()];
        for f in 0..FOLDS {
            let train: Vec<usize> = (0..g).filter(|&i| fold_of[i] != f).collect();
            let held: Vec<usize> = (0..g).filter(|&i| fold_of[i] == f).collect();
            let ridge = KernelRidge::new(&groups, &train, &scored);
            for (e, &lambda) in cv_error.iter_mut().zip(&LAMBDAS) {
                *e += ridge.held_out_error(&groups, &held, lambda);
            }
        }
        let total: f64 = groups.count.iter().sum();
        cv_error
            .iter_mut()
            .for_each(|e| *e /= total * scored.len() as f64);
        let best = (0..LAMBDAS.len())
            .min_by(|&a, &b| cv_error[a].total_cmp(&cv_error[b]))
            .unwrap_or(0);
        let all_groups: Vec<usize> = (0..g).collect();
        let all_outputs: Vec<usize> = (0..dy).collect();
        let (w, b) = KernelRidge::new(&groups, &all_groups, &all_outputs).weights(LAMBDAS[best]);
        prior.weight = w.iter().map(|&v| v as f32).collect();
        prior.bias = b.iter().map(|&v| v as f32).collect();
        prior.lambda = LAMBDAS[best];
        prior.cv_error = cv_error;
        prior
    }

    /// The action prior: `fit` with every clip's trajectory replaced by the
    /// mean trajectory of the train clips of its action. A linear map of the
    /// text onto its action's mean motion, so the object words, which a plain
    /// ridge fits to each task's few clips, carry nothing (the labels are
    /// used at fitting time only; the prior reads the text features).
    pub fn fit_action_means(batch: &ClipBatch) -> TextPrior {
        let dy = batch.frames * batch.dims.pose;
        let mut sums: BTreeMap<u32, (Vec<f64>, f64)> = BTreeMap::new();
        for (i, l) in batch.labels.iter().enumerate() {
            let e = sums.entry(l.action).or_insert_with(|| (vec![0.0; dy], 0.0));
            e.0.iter_mut()
                .zip(&batch.trajectory[i * dy..(i + 1) * dy])
                .for_each(|(a, &y)| *a += y as f64);
            e.1 += 1.0;
        }
        let mut means = batch.clone();
        for (i, l) in batch.labels.iter().enumerate() {
            let (sum, n) = &sums[&l.action];
            means.trajectory[i * dy..(i + 1) * dy]
                .iter_mut()
                .zip(sum)
                .for_each(|(y, &s)| *y = (s / n) as f32);
        }
        TextPrior::fit(&means)
    }

    /// The prior of each row of `text` [B, text] on the host: [B, out].
    pub fn predict(&self, text: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(text.len() / self.text_dim.max(1) * self.out_dim);
        for x in text.chunks_exact(self.text_dim) {
            let mut y: Vec<f32> = self.bias.clone();
            for (k, &xk) in x.iter().enumerate() {
                if xk != 0.0 {
                    let row = &self.weight[k * self.out_dim..(k + 1) * self.out_dim];
                    y.iter_mut().zip(row).for_each(|(a, &w)| *a += xk * w);
                }
            }
            out.extend(y);
        }
        out
    }
}

/// A model's outputs (standardised trajectory [B, T, pose], contact logits)
/// with the stored prior of the batch's (standardised) text added to the
/// trajectory. The prior is a constant: no gradient reaches it.
pub fn with_prior(
    store: &ParamStore,
    tape: &Tape,
    batch: &ClipBatch,
    (trajectory, logits): (Var, Var),
) -> Result<(Var, Var)> {
    let y = prior_trajectory(store, batch)?.reshape(trajectory.shape())?;
    Ok((ag::add(&trajectory, &tape.constant(y))?, logits))
}

/// The stored prior of `batch`'s (standardised) text: [B, T·70] in the
/// model's standardised trajectory units.
pub fn prior_trajectory(store: &ParamStore, batch: &ClipBatch) -> Result<Tensor> {
    let w = store.get(WEIGHT)?;
    let b = store.get(BIAS)?;
    let text = Tensor::from_slice(w.ctx(), &batch.text_features, &batch.text_shape())?;
    ew::add(&crate::ops::matmul::mm(&text, w)?, b)
}

/// Fold of group `i`: a fixed scramble of the group order (groups come in
/// first-clip order, and neighbouring clips may share an object).
fn fold(i: usize, folds: usize) -> usize {
    let h = (i as u64 ^ 0x9e37_79b9_7f4a_7c15).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    ((h >> 32) % folds as u64) as usize
}

/// The train clips grouped by their text (one group per task): the group's
/// text, clip count and mean trajectory. Clips of one text share their
/// input, so a ridge on clips is a ridge on groups weighted by count (plus
/// a constant: the spread within each group).
struct Groups {
    dx: usize,
    dy: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    count: Vec<f64>,
    /// Per-output variance over the clips (the error's unit; 1 for an
    /// output that is constant, as `Standardize` treats it).
    var_y: Vec<f64>,
}

impl Groups {
    fn of(batch: &ClipBatch) -> Groups {
        let (dx, dy) = (batch.dims.text, batch.frames * batch.dims.pose);
        let mut index: BTreeMap<Vec<u32>, usize> = BTreeMap::new();
        let mut g = Groups {
            dx,
            dy,
            x: Vec::new(),
            y: Vec::new(),
            count: Vec::new(),
            var_y: Standardize::fit(&batch.trajectory, dy)
                .std
                .iter()
                .map(|&s| (s as f64).powi(2))
                .collect(),
        };
        let n = batch.len();
        for i in 0..n {
            let text = &batch.text_features[i * dx..(i + 1) * dx];
            let traj = &batch.trajectory[i * dy..(i + 1) * dy];
            let key: Vec<u32> = text.iter().map(|v| v.to_bits()).collect();
            let next = g.count.len();
            let k = *index.entry(key).or_insert(next);
            if k == next {
                g.x.extend(text.iter().map(|&v| v as f64));
                g.y.extend(std::iter::repeat_n(0.0, dy));
                g.count.push(0.0);
            }
            g.count[k] += 1.0;
            for (a, &v) in g.y[k * dy..(k + 1) * dy].iter_mut().zip(traj) {
                *a += v as f64;
            }
        }
        for (k, &c) in g.count.iter().enumerate() {
            g.y[k * dy..(k + 1) * dy].iter_mut().for_each(|a| *a /= c);
        }
        g
    }

    fn xrow(&self, k: usize) -> &[f64] {
        &self.x[k * self.dx..(k + 1) * self.dx]
    }

    fn yrow(&self, k: usize) -> &[f64] {
        &self.y[k * self.dy..(k + 1) * self.dy]
    }
}

/// A count-weighted ridge over some groups in its kernel form (there are
/// fewer train tasks than text features): with the text standardised over
/// those groups' clips (so the penalty is the same for every feature),
/// rows scaled by √count, and the intercept left unpenalised,
/// weight = Zᵀ (Z Zᵀ + λI)⁻¹ Y.
struct KernelRidge {
    x_mean: Vec<f64>,
    x_scale: Vec<f64>,
    /// The modelled outputs (indices into the trajectory's T·pose).
    outputs: Vec<usize>,
    y_mean: Vec<f64>,
    /// √count · standardised text [g, dx].
    z: Vec<f64>,
    /// √count · centred mean trajectory [g, outputs].
    y: Vec<f64>,
    /// Z Zᵀ [g, g].
    kernel: Vec<f64>,
    rows: Vec<usize>,
}

impl KernelRidge {
    fn new(groups: &Groups, rows: &[usize], outputs: &[usize]) -> KernelRidge {
        let dx = groups.dx;
        let n: f64 = rows.iter().map(|&k| groups.count[k]).sum();
        let mut x_mean = vec![0.0; dx];
        let mut y_mean = vec![0.0; outputs.len()];
        for &k in rows {
            let c = groups.count[k] / n;
            x_mean
                .iter_mut()
                .zip(groups.xrow(k))
                .for_each(|(m, &x)| *m += c * x);
            for (m, &o) in y_mean.iter_mut().zip(outputs) {
                *m += c * groups.yrow(k)[o];
            }
        }
        let mut x_var = vec![0.0; dx];
        for &k in rows {
            let c = groups.count[k] / n;
            for ((v, &x), m) in x_var.iter_mut().zip(groups.xrow(k)).zip(&x_mean) {
                *v += c * (x - m).powi(2);
            }
        }
        // A constant feature carries nothing: scale 0 drops it.
        let x_scale: Vec<f64> = x_var
            .iter()
            .map(|&v| if v > 1e-12 { 1.0 / v.sqrt() } else { 0.0 })
            .collect();
        let g = rows.len();
        let mut z = Vec::with_capacity(g * dx);
        let mut y = Vec::with_capacity(g * outputs.len());
        for &k in rows {
            let root = groups.count[k].sqrt();
            z.extend(
                groups
                    .xrow(k)
                    .iter()
                    .zip(&x_mean)
                    .zip(&x_scale)
                    .map(|((&x, m), s)| root * (x - m) * s),
            );
            y.extend(
                outputs
                    .iter()
                    .zip(&y_mean)
                    .map(|(&o, m)| root * (groups.yrow(k)[o] - m)),
            );
        }
        let mut kernel = vec![0.0; g * g];
        for a in 0..g {
            for b in 0..=a {
                let v = dot(&z[a * dx..(a + 1) * dx], &z[b * dx..(b + 1) * dx]);
                kernel[a * g + b] = v;
                kernel[b * g + a] = v;
            }
        }
        KernelRidge {
            x_mean,
            x_scale,
            outputs: outputs.to_vec(),
            y_mean,
            z,
            y,
            kernel,
            rows: rows.to_vec(),
        }
    }

    fn factor(&self, lambda: f64) -> Vec<f64> {
        let g = self.rows.len();
        let mut a = self.kernel.clone();
        for i in 0..g {
            a[i * g + i] += lambda;
        }
        cholesky_in_place(&mut a, g);
        a
    }

    /// The standardised text of a row of another group.
    fn standardise(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.x_mean)
            .zip(&self.x_scale)
            .map(|((&x, m), s)| (x - m) * s)
            .collect()
    }

    /// Σ over the groups `held` of count · Σ_outputs (ȳ − ŷ)² / var.
    fn held_out_error(&self, groups: &Groups, held: &[usize], lambda: f64) -> f64 {
        let (g, dx, m) = (self.rows.len(), groups.dx, self.outputs.len());
        let l = self.factor(lambda);
        // S = (K + λI)⁻¹ Z zₕᵀ [g, h], one column per held-out group.
        let h = held.len();
        let mut s = vec![0.0; g * h];
        for (c, &k) in held.iter().enumerate() {
            let zh = self.standardise(groups.xrow(k));
            for r in 0..g {
                s[r * h + c] = dot(&self.z[r * dx..(r + 1) * dx], &zh);
            }
        }
        cholesky_solve(&l, g, &mut s, h);
        let mut total = 0.0;
        let mut pred = vec![0.0; m];
        for (c, &k) in held.iter().enumerate() {
            pred.copy_from_slice(&self.y_mean);
            for r in 0..g {
                let f = s[r * h + c];
                pred.iter_mut()
                    .zip(&self.y[r * m..(r + 1) * m])
                    .for_each(|(p, &y)| *p += f * y);
            }
            let truth = groups.yrow(k);
            let e: f64 = pred
                .iter()
                .zip(&self.outputs)
                .map(|(p, &o)| (p - truth[o]).powi(2) / groups.var_y[o])
                .sum();
            total += groups.count[k] * e;
        }
        total
    }

    /// (weight [dx, outputs], bias [outputs]) in the raw text units.
    fn weights(&self, lambda: f64) -> (Vec<f64>, Vec<f64>) {
        let (g, m) = (self.rows.len(), self.outputs.len());
        let dx = self.x_mean.len();
        let l = self.factor(lambda);
        let mut alpha = self.y.clone();
        cholesky_solve(&l, g, &mut alpha, m);
        // The standardised weight Zᵀ α (a dropped feature's z is 0), then
        // back to raw text:
        // y = Σ_j (x_j − m_j) s_j w_j + ȳ.
        let mut w = vec![0.0; dx * m];
        for r in 0..g {
            let ar = &alpha[r * m..(r + 1) * m];
            for j in 0..dx {
                let zj = self.z[r * dx + j];
                if zj != 0.0 {
                    w[j * m..(j + 1) * m]
                        .iter_mut()
                        .zip(ar)
                        .for_each(|(v, &a)| *v += zj * a);
                }
            }
        }
        let mut bias = self.y_mean.clone();
        for j in 0..dx {
            let s = self.x_scale[j];
            let row = &mut w[j * m..(j + 1) * m];
            row.iter_mut().for_each(|v| *v *= s);
            let mean = self.x_mean[j];
            bias.iter_mut()
                .zip(row.iter())
                .for_each(|(b, &v)| *b -= mean * v);
        }
        (w, bias)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The lower Cholesky factor of the symmetric positive definite `a` [n, n],
/// written over its lower triangle.
fn cholesky_in_place(a: &mut [f64], n: usize) {
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = if i == j {
                s.max(1e-300).sqrt()
            } else {
                s / a[j * n + j]
            };
        }
    }
}

/// Solves L Lᵀ X = B for `b` [n, m] (row-major) in place, L from
/// `cholesky_in_place`.
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64], m: usize) {
    for i in 0..n {
        for k in 0..i {
            let f = l[i * n + k];
            if f != 0.0 {
                let (head, tail) = b.split_at_mut(i * m);
                tail[..m]
                    .iter_mut()
                    .zip(&head[k * m..(k + 1) * m])
                    .for_each(|(x, &y)| *x -= f * y);
            }
        }
        let d = l[i * n + i];
        b[i * m..(i + 1) * m].iter_mut().for_each(|x| *x /= d);
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            let f = l[k * n + i];
            if f != 0.0 {
                let (head, tail) = b.split_at_mut(k * m);
                head[i * m..(i + 1) * m]
                    .iter_mut()
                    .zip(&tail[..m])
                    .for_each(|(x, &y)| *x -= f * y);
            }
        }
        let d = l[i * n + i];
        b[i * m..(i + 1) * m].iter_mut().for_each(|x| *x /= d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{ClipLabels, FeatureDims};
    use crate::nn::HostRng;

    /// `tasks` tasks of `per_task` clips, T = 2, pose 2, text `dx`; the
    /// trajectory of clip i is `traj(task, i)`.
    fn batch(
        dx: usize,
        tasks: usize,
        per_task: usize,
        text: impl Fn(usize) -> Vec<f32>,
        label: impl Fn(usize) -> u32,
        traj: impl Fn(usize, usize) -> Vec<f32>,
    ) -> ClipBatch {
        let dims = FeatureDims {
            pose: 2,
            vertices: 1,
            image: 1,
            text: dx,
        };
        let n = tasks * per_task;
        let mut b = ClipBatch {
            clips: (0..n as u32).collect(),
            frames: 2,
            dims,
            trajectory: Vec::new(),
            raw_trajectory: None,
            contacts: vec![0.0; n * 2],
            contact_known: vec![false; n * 2],
            contact_points: vec![0.0; n * 6],
            image_features: vec![0.0; n],
            image_features_nohand: vec![0.0; n],
            goal_features: vec![0.0; n],
            goal_features_nohand: vec![0.0; n],
            text_features: Vec::new(),
            labels: Vec::new(),
            hand_visible: vec![true; n],
            frame_features: Vec::new(),
        };
        for task in 0..tasks {
            for i in 0..per_task {
                b.text_features.extend(text(task));
                b.trajectory.extend(traj(task, i));
                b.labels.push(ClipLabels {
                    action: label(task),
                    task: task as u32,
                    ..ClipLabels::default()
                });
            }
        }
        b
    }

    #[test]
    fn cholesky_solves_a_small_system() {
        // A = [[4, 2], [2, 3]], B = A · [[1, 2], [3, -1]].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        let mut b = vec![10.0, 6.0, 11.0, 1.0];
        cholesky_in_place(&mut a, 2);
        cholesky_solve(&a, 2, &mut b, 2);
        for (x, want) in b.iter().zip([1.0, 2.0, 3.0, -1.0]) {
            assert!((x - want).abs() < 1e-12, "{b:?}");
        }
    }

    #[test]
    fn ridge_recovers_a_noiseless_linear_map_with_a_weak_penalty() {
        // y = x · W + b exactly, 40 tasks of 6 text features: cross-validation
        // must pick the weakest λ and the fit must predict unseen texts.
        let mut rng = HostRng::new(3);
        let texts: Vec<Vec<f32>> = (0..41).map(|_| rng.normal_vec(6, 1.0)).collect();
        let w = rng.normal_vec(6 * 4, 1.0);
        let map = |x: &[f32]| -> Vec<f32> {
            (0..4)
                .map(|o| 0.5 + (0..6).map(|j| x[j] * w[j * 4 + o]).sum::<f32>())
                .collect()
        };
        let b = batch(6, 40, 2, |t| texts[t].clone(), |_| 0, |t, _| map(&texts[t]));
        let prior = TextPrior::fit(&b);
        assert_eq!(prior.lambda, LAMBDAS[0], "cv errors {:?}", prior.cv_error);
        let got = prior.predict(&texts[40]);
        for (g, want) in got.iter().zip(map(&texts[40])) {
            assert!((g - want).abs() < 0.05, "{got:?} vs {:?}", map(&texts[40]));
        }
    }

    #[test]
    fn ridge_shrinks_when_the_text_carries_only_noise() {
        // The trajectory ignores the text: the held-out error is lowest at
        // the strongest penalty, and the prior is about the mean.
        let mut rng = HostRng::new(5);
        let texts: Vec<Vec<f32>> = (0..40).map(|_| rng.normal_vec(8, 1.0)).collect();
        let noise: Vec<Vec<f32>> = (0..80).map(|_| rng.normal_vec(4, 1.0)).collect();
        let b = batch(
            8,
            40,
            2,
            |t| texts[t].clone(),
            |_| 0,
            |t, i| noise[2 * t + i].clone(),
        );
        let prior = TextPrior::fit(&b);
        assert!(
            prior.lambda >= 1000.0,
            "λ {} cv {:?}",
            prior.lambda,
            prior.cv_error
        );
        let mean: Vec<f32> = (0..4)
            .map(|o| noise.iter().map(|n| n[o]).sum::<f32>() / 80.0)
            .collect();
        for (g, m) in prior.predict(&texts[0]).iter().zip(&mean) {
            assert!((g - m).abs() < 0.1, "{g} vs mean {m}");
        }
    }

    #[test]
    fn action_prior_maps_each_text_to_its_action_mean() {
        // Text = one-hot action + one-hot object; every (action, object)
        // task has its own random motion. The action prior of a text is its
        // action's mean over the train clips, whatever the object.
        let (actions, objects) = (4, 12);
        let mut rng = HostRng::new(7);
        let motion: Vec<Vec<f32>> = (0..actions * objects)
            .map(|_| rng.normal_vec(4, 1.0))
            .collect();
        let text = |t: usize| -> Vec<f32> {
            let mut x = vec![0.0; actions + objects];
            x[t % actions] = 1.0;
            x[actions + t / actions] = 0.7;
            x
        };
        let b = batch(
            actions + objects,
            actions * objects,
            1,
            text,
            |t| (t % actions) as u32,
            |t, _| motion[t].clone(),
        );
        let prior = TextPrior::fit_action_means(&b);
        for t in [0, 5, 22, 47] {
            let a = t % actions;
            let members: Vec<&Vec<f32>> = (0..actions * objects)
                .filter(|u| u % actions == a)
                .map(|u| &motion[u])
                .collect();
            let got = prior.predict(&text(t));
            for (o, g) in got.iter().enumerate() {
                let want = members.iter().map(|m| m[o]).sum::<f32>() / members.len() as f32;
                assert!(
                    (g - want).abs() < 0.05,
                    "task {t} output {o}: {g} vs {want}"
                );
            }
        }
    }

    #[test]
    fn too_few_tasks_give_the_zero_prior() {
        let b = batch(
            3,
            4,
            2,
            |t| vec![t as f32, 1.0, 0.0],
            |_| 0,
            |t, i| {
                vec![t as f32; 4]
                    .into_iter()
                    .map(|v| v + i as f32)
                    .collect()
            },
        );
        let prior = TextPrior::fit(&b);
        assert_eq!(prior.lambda, 0.0);
        assert!(prior.weight.iter().all(|&w| w == 0.0));
        assert!(prior.bias.iter().all(|&b| b == 0.0));
    }

    #[test]
    fn prior_kind_parses_its_names() {
        for k in [PriorKind::Off, PriorKind::Ridge, PriorKind::Action] {
            assert_eq!(PriorKind::parse(k.name()).unwrap(), k);
        }
        assert!(PriorKind::parse("on").is_err());
    }
}
