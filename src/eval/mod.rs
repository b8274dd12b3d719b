//! Evaluation (SPEC §6): a `Predict` model on a list of clips for one
//! `Conditioning`, scored with MPJPE / PA-MPJPE (cm, 21 keypoints of the
//! MANO meshes of the predicted and ground-truth trajectories, all T frames,
//! one similarity per clip trajectory for PA) and micro contact
//! precision/recall/F1 (sigmoid > 0.5); `metrics.json` and a markdown
//! table (`metrics_file`); the Figure-6 pictures and mesh files of
//! predictions (`figure`, with its inputs column from `figure_inputs` and
//! `input_image`; `mesh_io`), the run report (`report`) and the statistics
//! of a synthetic world (`world_stats`).

pub mod figure;
pub mod figure_inputs;
pub mod hands;
pub mod input_image;
pub mod mesh_io;
pub mod metrics_file;
pub mod paired;
pub mod report;
pub mod world_stats;

use anyhow::{bail, Context as _};

use crate::data::{ClipBatch, Dataset};
use crate::metrics::{ContactMetrics, ContactScores, PoseMetrics};
use crate::model::trajectory::DIM;
use crate::model::{Conditioning, Predict, Prediction, Setting, Variant};
use crate::ops::lbs::NUM_VERTS;

pub use hands::HandSkinner;
pub use metrics_file::{markdown_table, ClipScore, MetricsFile, SampleStats, SettingResult};

/// The two settings × two variants of Table 1.
pub fn all_conditions() -> Vec<(Setting, Variant)> {
    let mut v = Vec::new();
    for s in [Setting::Forecast, Setting::Interp] {
        for h in [Variant::Hand, Variant::NoHand] {
            v.push((s, h));
        }
    }
    v
}

pub fn parse_setting(s: &str) -> anyhow::Result<Setting> {
    match s {
        "forecast" => Ok(Setting::Forecast),
        "interp" => Ok(Setting::Interp),
        other => bail!("unknown setting {other:?}: expected forecast or interp"),
    }
}

pub fn parse_variant(s: &str) -> anyhow::Result<Variant> {
    match s {
        "hand" => Ok(Variant::Hand),
        "nohand" => Ok(Variant::NoHand),
        other => bail!("unknown variant {other:?}: expected hand or nohand"),
    }
}

/// Checks a prediction's sizes against its batch.
pub fn check_prediction(p: &Prediction, batch: &ClipBatch, what: &str) -> anyhow::Result<()> {
    let (b, t) = (batch.len(), batch.frames);
    if p.frames != t
        || p.trajectory.len() != b * t * DIM
        || p.contact_logits.len() != b * t * NUM_VERTS
    {
        bail!(
            "{what}: prediction of {} frames with {} trajectory and {} contact values; \
             expected {t} frames, [{b}, {t}, {DIM}] = {} and [{b}, {t}, {NUM_VERTS}] = {}",
            p.frames,
            p.trajectory.len(),
            p.contact_logits.len(),
            b * t * DIM,
            b * t * NUM_VERTS
        );
    }
    if let Some(i) = p.trajectory.iter().position(|v| !v.is_finite()) {
        bail!("{what}: predicted trajectory value {i} is not finite");
    }
    Ok(())
}

/// Scores `predictor` on `clips` of `data` under `cond`, in batches: the
/// accumulated pose and contact metrics and each clip's own figures.
pub fn evaluate(
    predictor: &mut dyn Predict,
    data: &Dataset,
    clips: &[u32],
    cond: Conditioning,
    skinner: &HandSkinner,
    batch_size: usize,
) -> anyhow::Result<(PoseMetrics, ContactMetrics, Vec<ClipScore>)> {
    if clips.is_empty() {
        bail!("evaluation on no clips");
    }
    let what = format!("{} {}", cond.setting.name(), cond.variant.name());
    let mut pose = PoseMetrics::new();
    let mut contact = ContactMetrics::new(ContactScores::Logits);
    let mut per_clip = Vec::with_capacity(clips.len());
    for batch in data.batches(clips, batch_size.max(1), None, false) {
        let p = predictor
            .predict(&batch, cond)
            .with_context(|| format!("predicting {what} for clips {:?}", batch.clips))?;
        check_prediction(&p, &batch, &what)?;
        let (b, t) = (batch.len(), batch.frames);
        let pred = skinner.skin(&p.trajectory, "predicted trajectory")?;
        let gt = skinner.skin(&batch.trajectory, "ground-truth trajectory")?;
        let e = pose.add_host(&pred.keypoints, &gt.keypoints, &[b, t, 21, 3])?;
        let labels: Vec<u8> = batch.contacts.iter().map(|&c| (c > 0.5) as u8).collect();
        let entries = t * NUM_VERTS;
        for c in 0..b {
            let range = c * entries..(c + 1) * entries;
            let n = contact.add_host(&p.contact_logits[range.clone()], &labels[range]);
            per_clip.push(ClipScore {
                clip: batch.clips[c],
                mpjpe_cm: e.mpjpe_cm[c],
                pa_mpjpe_cm: e.pa_mpjpe_cm[c],
                contact_tp_fp_fn: [n.true_positives, n.false_positives, n.false_negatives],
            });
        }
    }
    Ok((pose, contact, per_clip))
}

/// One table cell group from the accumulated metrics.
pub fn result_of(
    method: &str,
    cond: Conditioning,
    pose: &PoseMetrics,
    contact: &ContactMetrics,
) -> SettingResult {
    SettingResult {
        method: method.to_string(),
        setting: cond.setting.name().to_string(),
        variant: cond.variant.name().to_string(),
        mpjpe_cm: pose.mpjpe_cm(),
        pa_mpjpe_cm: pose.pa_mpjpe_cm(),
        f1: contact.f1(),
        precision: contact.precision(),
        recall: contact.recall(),
        clips: pose.clips(),
        contact_entries: contact.counts.entries,
        stochastic: cond.stochastic,
        multi: None,
        per_clip: Vec::new(),
    }
}

/// The most `eval --samples` takes: each sample is a full pass over the
/// clips, so more than this is a typo rather than a plan.
pub const MAX_SAMPLES: usize = 256;

/// N predictions per clip of `predictor` under `setting`/`variant`:
/// best-of-N and mean-of-N MPJPE, the means of PA-MPJPE and F1, and the
/// samples' diversity. With `draw` the N come from `predict` with
/// `stochastic` set (each call a new sample); without, the method is
/// deterministic and its one prediction stands for all N (best = mean,
/// diversity 0), so it is computed once.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_samples(
    predictor: &mut dyn Predict,
    data: &Dataset,
    clips: &[u32],
    setting: Setting,
    variant: Variant,
    samples: usize,
    draw: bool,
    skinner: &HandSkinner,
    batch_size: usize,
) -> anyhow::Result<SampleStats> {
    if samples == 0 || samples > MAX_SAMPLES {
        bail!("{samples} samples per clip: give 1 to {MAX_SAMPLES}");
    }
    if clips.is_empty() {
        bail!("evaluation on no clips");
    }
    let cond = Conditioning {
        setting,
        variant,
        stochastic: draw,
    };
    let what = format!("{} {}", setting.name(), variant.name());
    let draws = if draw { samples } else { 1 };
    let mut pose = vec![PoseMetrics::new(); draws];
    let mut contact = vec![ContactMetrics::new(ContactScores::Logits); draws];
    let (mut best_sum, mut diversity_sum, mut seen) = (0.0f64, 0.0f64, 0usize);
    for batch in data.batches(clips, batch_size.max(1), None, false) {
        let (b, t) = (batch.len(), batch.frames);
        let gt = skinner.skin(&batch.trajectory, "ground-truth trajectory")?;
        let labels: Vec<u8> = batch.contacts.iter().map(|&c| (c > 0.5) as u8).collect();
        let mut keypoints = Vec::with_capacity(draws);
        let mut best = vec![f64::INFINITY; b];
        for s in 0..draws {
            let p = predictor
                .predict(&batch, cond)
                .with_context(|| format!("sample {s} of {what} for clips {:?}", batch.clips))?;
            check_prediction(&p, &batch, &what)?;
            let pred = skinner.skin(&p.trajectory, "predicted trajectory")?;
            let e = pose[s].add_host(&pred.keypoints, &gt.keypoints, &[b, t, 21, 3])?;
            contact[s].add_host(&p.contact_logits, &labels);
            for (m, e) in best.iter_mut().zip(&e.mpjpe_cm) {
                *m = m.min(*e);
            }
            keypoints.push(pred.keypoints);
        }
        best_sum += best.iter().sum::<f64>();
        for c in 0..b {
            diversity_sum += pairwise_distance_cm(&keypoints, c, t * 21);
        }
        seen += b;
    }
    let mean = |f: &dyn Fn(usize) -> f64| (0..draws).map(f).sum::<f64>() / draws as f64;
    Ok(SampleStats {
        samples,
        drawn: draw,
        best_of_n_mpjpe_cm: best_sum / seen as f64,
        mean_mpjpe_cm: mean(&|s| pose[s].mpjpe_cm()),
        mean_pa_mpjpe_cm: mean(&|s| pose[s].pa_mpjpe_cm()),
        mean_f1: mean(&|s| contact[s].f1()),
        diversity_cm: diversity_sum / seen as f64,
    })
}

/// Clip `c`'s mean joint distance (cm) over its `points` joints × frames
/// and every pair of `samples` (each [clips, points, 3] in metres); 0 for
/// fewer than two samples.
pub fn pairwise_distance_cm(samples: &[Vec<f32>], c: usize, points: usize) -> f64 {
    let n = samples.len();
    if n < 2 {
        return 0.0;
    }
    let clip = |s: usize| &samples[s][c * points * 3..(c + 1) * points * 3];
    let mut total = 0.0f64;
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (clip(i), clip(j));
            for k in 0..points {
                let d: f64 = (0..3)
                    .map(|x| (a[3 * k + x] as f64 - b[3 * k + x] as f64).powi(2))
                    .sum();
                total += d.sqrt();
            }
        }
    }
    100.0 * total / (points * n * (n - 1) / 2) as f64
}

/// Every (setting, variant) of `conditions` for one method.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_method(
    method: &str,
    predictor: &mut dyn Predict,
    data: &Dataset,
    clips: &[u32],
    conditions: &[(Setting, Variant)],
    stochastic: bool,
    skinner: &HandSkinner,
    batch_size: usize,
) -> anyhow::Result<Vec<SettingResult>> {
    evaluate_method_samples(
        method, predictor, data, clips, conditions, stochastic, None, skinner, batch_size,
    )
}

/// `evaluate_method`, and with `samples = Some((n, draw))` for n > 1 also
/// each setting's `evaluate_samples` figures (after its deterministic
/// pass, so that pass is the one `--samples 1` gives).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_method_samples(
    method: &str,
    predictor: &mut dyn Predict,
    data: &Dataset,
    clips: &[u32],
    conditions: &[(Setting, Variant)],
    stochastic: bool,
    samples: Option<(usize, bool)>,
    skinner: &HandSkinner,
    batch_size: usize,
) -> anyhow::Result<Vec<SettingResult>> {
    let mut out = Vec::new();
    for &(setting, variant) in conditions {
        let cond = Conditioning {
            setting,
            variant,
            stochastic,
        };
        let (pose, contact, per_clip) = evaluate(predictor, data, clips, cond, skinner, batch_size)
            .with_context(|| format!("evaluating {method}"))?;
        let mut row = result_of(method, cond, &pose, &contact);
        row.per_clip = per_clip;
        if let Some((n, draw)) = samples.filter(|&(n, _)| n > 1) {
            row.multi = Some(
                evaluate_samples(
                    predictor, data, clips, setting, variant, n, draw, skinner, batch_size,
                )
                .with_context(|| format!("sampling {method}"))?,
            );
        }
        out.push(row);
    }
    Ok(out)
}
