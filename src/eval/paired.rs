//! Two methods compared clip by clip on the same clips: the difference in
//! MPJPE and PA-MPJPE (the mean of the per-clip differences, which is the
//! difference of the table's figures) and in micro contact F1, each with a
//! 95% paired bootstrap interval: the clips are resampled with replacement,
//! the same draw for both methods.
//!
//! With 60 clips two methods can differ by tenths of a centimetre from
//! which clips happen to be in the part. An interval that excludes 0 says
//! a gap is larger than that. It says nothing about training noise (another
//! seed trains other models); only more runs measure that.

use std::collections::HashMap;

use super::metrics_file::{ClipScore, SettingResult};
use crate::metrics::ContactCounts;
use crate::nn::HostRng;

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 2000;
/// The resampling is seeded, so a report is reproducible.
const SEED: u64 = 0x0b00_75ed;

/// The comparisons a benchmark reports: each two-stage method against its
/// single-stage counterpart (the paper's claim).
pub const PAPER_PAIRS: [(&str, &str); 3] = [
    ("LatentAct", "HCTFormer"),
    ("LatentAct (expected codes)", "HCTFormer"),
    ("LatentAct-Diff", "HCTDiff"),
];

/// A difference (first method minus second) and its 95% interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub diff: f64,
    pub low: f64,
    pub high: f64,
}

impl Interval {
    /// Whether the interval lies wholly on one side of 0.
    pub fn excludes_zero(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }
}

/// First minus second, over the clips both were scored on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairedDiff {
    pub clips: usize,
    pub mpjpe_cm: Interval,
    pub pa_mpjpe_cm: Interval,
    pub f1: Interval,
}

fn f1_of(scores: &[&ClipScore], picks: &[usize]) -> f64 {
    let mut c = ContactCounts::default();
    for &i in picks {
        let [tp, fp, fn_] = scores[i].contact_tp_fp_fn;
        c.true_positives += tp;
        c.false_positives += fp;
        c.false_negatives += fn_;
    }
    c.f1()
}

fn mean_of(values: &[f64], picks: &[usize]) -> f64 {
    picks.iter().map(|&i| values[i]).sum::<f64>() / picks.len() as f64
}

/// The 2.5% and 97.5% points of `draws` (sorted here).
fn percentile_interval(diff: f64, mut draws: Vec<f64>) -> Interval {
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| draws[((draws.len() - 1) as f64 * q).round() as usize];
    Interval {
        diff,
        low: at(0.025),
        high: at(0.975),
    }
}

/// `a` minus `b` with paired bootstrap intervals, or None when either has
/// no per-clip figures or they were scored on different clips.
pub fn paired_difference(a: &SettingResult, b: &SettingResult) -> Option<PairedDiff> {
    if a.per_clip.is_empty() || a.per_clip.len() != b.per_clip.len() {
        return None;
    }
    let by_clip: HashMap<u32, &ClipScore> = b.per_clip.iter().map(|s| (s.clip, s)).collect();
    let second: Vec<&ClipScore> = a
        .per_clip
        .iter()
        .map(|s| by_clip.get(&s.clip).copied())
        .collect::<Option<_>>()?;
    let first: Vec<&ClipScore> = a.per_clip.iter().collect();
    let n = first.len();
    let d_mpjpe: Vec<f64> = (0..n)
        .map(|i| first[i].mpjpe_cm - second[i].mpjpe_cm)
        .collect();
    let d_pa: Vec<f64> = (0..n)
        .map(|i| first[i].pa_mpjpe_cm - second[i].pa_mpjpe_cm)
        .collect();
    let all: Vec<usize> = (0..n).collect();
    let f1_diff = |picks: &[usize]| f1_of(&first, picks) - f1_of(&second, picks);
    let mut rng = HostRng::new(SEED);
    let mut draws = [Vec::new(), Vec::new(), Vec::new()];
    let mut picks = vec![0usize; n];
    for _ in 0..RESAMPLES {
        for p in picks.iter_mut() {
            *p = (rng.next_u64() % n as u64) as usize;
        }
        draws[0].push(mean_of(&d_mpjpe, &picks));
        draws[1].push(mean_of(&d_pa, &picks));
        draws[2].push(f1_diff(&picks));
    }
    let [m, pa, f1] = draws;
    Some(PairedDiff {
        clips: n,
        mpjpe_cm: percentile_interval(mean_of(&d_mpjpe, &all), m),
        pa_mpjpe_cm: percentile_interval(mean_of(&d_pa, &all), pa),
        f1: percentile_interval(f1_diff(&all), f1),
    })
}

fn cell(i: &Interval, digits: usize) -> String {
    let mark = if i.excludes_zero() { " *" } else { "" };
    format!(
        "{:+.d$} [{:+.d$}, {:+.d$}]{mark}",
        i.diff,
        i.low,
        i.high,
        d = digits
    )
}

/// A markdown table of `pairs` (first minus second) in every setting both
/// methods of a pair have rows for, or None when no pair has per-clip
/// figures in `results`.
pub fn paired_table(results: &[SettingResult], pairs: &[(&str, &str)]) -> Option<String> {
    let mut rows = Vec::new();
    for &(a, b) in pairs {
        for ra in results.iter().filter(|r| r.method == a) {
            let rb = results.iter().find(|r| {
                r.method == b
                    && r.setting == ra.setting
                    && r.variant == ra.variant
                    && r.stochastic == ra.stochastic
            });
            if let Some(d) = rb.and_then(|rb| paired_difference(ra, rb)) {
                rows.push(format!(
                    "| {a} − {b} | {} {} | {} | {} | {} | {} |",
                    ra.setting,
                    ra.variant,
                    d.clips,
                    cell(&d.mpjpe_cm, 2),
                    cell(&d.pa_mpjpe_cm, 2),
                    cell(&d.f1, 3)
                ));
            }
        }
    }
    if rows.is_empty() {
        return None;
    }
    Some(format!(
        "First method minus second, with 95% paired bootstrap intervals ({RESAMPLES} \
         resamples of the clips). Negative MPJPE and PA-MPJPE differences and positive F1 \
         differences favour the first method; * marks an interval that excludes 0. The \
         intervals cover which clips are in the part, not the training seed.\n\n\
         | Comparison | Setting | Clips | Δ MPJPE (cm) | Δ PA-MPJPE (cm) | Δ F1 |\n\
         |---|---|---:|---|---|---|\n{}\n",
        rows.join("\n")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, scores: &[(u32, f64, [u64; 3])]) -> SettingResult {
        SettingResult {
            method: method.into(),
            setting: "forecast".into(),
            variant: "hand".into(),
            mpjpe_cm: 0.0,
            pa_mpjpe_cm: 0.0,
            f1: 0.0,
            precision: 0.0,
            recall: 0.0,
            clips: scores.len(),
            contact_entries: 0,
            stochastic: false,
            multi: None,
            per_clip: scores
                .iter()
                .map(|&(clip, mpjpe_cm, counts)| ClipScore {
                    clip,
                    mpjpe_cm,
                    pa_mpjpe_cm: mpjpe_cm / 2.0,
                    contact_tp_fp_fn: counts,
                })
                .collect(),
        }
    }

    /// Noisy per-clip errors around `base` (the same noise for every call).
    fn noisy(method: &str, base: f64, shift: f64) -> SettingResult {
        let mut rng = HostRng::new(3);
        let scores: Vec<(u32, f64, [u64; 3])> = (0..60)
            .map(|c| (c, base + 2.0 * rng.uniform() + shift, [10, 5, 5]))
            .collect();
        row(method, &scores)
    }

    #[test]
    fn a_constant_shift_is_found_exactly_and_identical_methods_differ_by_nothing() {
        let a = noisy("A", 5.0, 0.0);
        let same = paired_difference(&a, &noisy("B", 5.0, 0.0)).unwrap();
        assert_eq!(same.clips, 60);
        for i in [same.mpjpe_cm, same.pa_mpjpe_cm, same.f1] {
            assert_eq!((i.diff, i.low, i.high), (0.0, 0.0, 0.0));
            assert!(!i.excludes_zero());
        }
        // Paired: a shift of 0.3 cm on every clip is exact although the
        // clips' own errors spread over 2 cm.
        let d = paired_difference(&a, &noisy("B", 5.0, 0.3)).unwrap();
        assert!((d.mpjpe_cm.diff + 0.3).abs() < 1e-9, "{:?}", d.mpjpe_cm);
        assert!((d.mpjpe_cm.low + 0.3).abs() < 1e-9 && (d.mpjpe_cm.high + 0.3).abs() < 1e-9);
        assert!(d.mpjpe_cm.excludes_zero());
        assert!((d.pa_mpjpe_cm.diff + 0.15).abs() < 1e-9);
    }

    #[test]
    fn unrelated_noise_gives_an_interval_around_the_difference_that_holds_zero() {
        let mut rng = HostRng::new(9);
        let mut draw = |m: &str| -> SettingResult {
            let s: Vec<_> = (0..60)
                .map(|c| (c, 5.0 + rng.normal(), [10, 5, 5]))
                .collect();
            row(m, &s)
        };
        let (a, b) = (draw("A"), draw("B"));
        let d = paired_difference(&a, &b).unwrap();
        // The difference of unit-variance noise over 60 clips: sd √2/√60 ≈ 0.18.
        assert!(d.mpjpe_cm.low < d.mpjpe_cm.diff && d.mpjpe_cm.diff < d.mpjpe_cm.high);
        let width = d.mpjpe_cm.high - d.mpjpe_cm.low;
        assert!((0.4..1.1).contains(&width), "width {width}");
        assert!(d.mpjpe_cm.diff.abs() < 0.6);
    }

    #[test]
    fn f1_is_the_micro_f1_of_the_summed_counts() {
        // A: every clip 10 TP, 0 FP, 10 FN -> P 1, R 0.5, F1 2/3.
        // B: every clip 10 TP, 10 FP, 0 FN -> P 0.5, R 1, F1 2/3.
        let a = row("A", &[(0, 1.0, [10, 0, 10]), (1, 1.0, [10, 0, 10])]);
        let b = row("B", &[(1, 1.0, [10, 10, 0]), (0, 1.0, [10, 10, 0])]);
        let d = paired_difference(&a, &b).unwrap();
        assert!(d.f1.diff.abs() < 1e-12);
        // C: half the clips perfect, half empty of predictions.
        let c = row("C", &[(0, 1.0, [20, 0, 0]), (1, 1.0, [0, 0, 20])]);
        let d = paired_difference(&c, &a).unwrap();
        // C: TP 20, FN 20 -> F1 2/3 as well; A the same counts summed.
        assert!(d.f1.diff.abs() < 1e-12);
    }

    #[test]
    fn rows_on_other_clips_or_without_per_clip_figures_are_not_compared() {
        let a = row("A", &[(0, 1.0, [1, 0, 0]), (1, 2.0, [1, 0, 0])]);
        let other = row("B", &[(0, 1.0, [1, 0, 0]), (2, 2.0, [1, 0, 0])]);
        assert!(paired_difference(&a, &other).is_none());
        let old = row("B", &[]);
        assert!(paired_difference(&a, &old).is_none());
        assert!(paired_table(&[a.clone(), old], &[("A", "B")]).is_none());
        let b = row("B", &[(1, 2.5, [1, 0, 0]), (0, 1.5, [1, 0, 0])]);
        let t = paired_table(&[a, b], &[("A", "B"), ("A", "missing")]).unwrap();
        assert_eq!(t.matches("| A − B | forecast hand | 2 |").count(), 1, "{t}");
        assert!(t.contains("-0.50 [-0.50, -0.50] *"), "{t}");
    }
}
