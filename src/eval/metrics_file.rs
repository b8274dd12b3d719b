//! `metrics.json` and the Table-1-style markdown table.
//!
//! ```json
//! {"preset": "small", "split": "task", "part": "test",
//!  "results": [{"method": "LatentAct", "setting": "forecast", "variant": "hand",
//!               "mpjpe_cm": 3.1, "pa_mpjpe_cm": 1.2, "f1": 0.41,
//!               "precision": 0.5, "recall": 0.35, "clips": 24,
//!               "per_clip": [{"clip": 7, "mpjpe_cm": 2.9, "pa_mpjpe_cm": 1.1,
//!                             "contact_tp_fp_fn": [310, 95, 140]}, ...]}, ...]}
//! ```

use std::path::Path;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use crate::model::{Setting, Variant};
use crate::tensor_io::write_atomic;

/// One (method, setting, variant) cell group of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SettingResult {
    pub method: String,
    /// "forecast" or "interp".
    pub setting: String,
    /// "hand" or "nohand".
    pub variant: String,
    pub mpjpe_cm: f64,
    pub pa_mpjpe_cm: f64,
    pub f1: f64,
    pub precision: f64,
    pub recall: f64,
    pub clips: usize,
    /// Frame × vertex entries the contact figures count.
    pub contact_entries: u64,
    /// Codes Gumbel-sampled instead of argmax.
    #[serde(default)]
    pub stochastic: bool,
    /// `eval --samples N` with N > 1: the figures over N predictions per
    /// clip (absent otherwise, so single-sample files stay as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub multi: Option<SampleStats>,
    /// Each clip's figures, in evaluation order, so two methods can be
    /// compared clip by clip (`eval::paired`); empty in files from before.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_clip: Vec<ClipScore>,
}

/// One clip's figures within a [`SettingResult`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipScore {
    pub clip: u32,
    pub mpjpe_cm: f64,
    pub pa_mpjpe_cm: f64,
    /// Contact true positives, false positives and false negatives over the
    /// clip's frame × vertex entries.
    pub contact_tp_fp_fn: [u64; 3],
}

/// Figures over N predictions per clip (`eval::evaluate_samples`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleStats {
    /// N.
    pub samples: usize,
    /// The N were drawn (`Conditioning::stochastic`); false for a
    /// deterministic method, whose one prediction stands for all N.
    pub drawn: bool,
    /// Per clip the lowest MPJPE of its N samples (minADE-style), averaged
    /// over clips as MPJPE is.
    pub best_of_n_mpjpe_cm: f64,
    /// MPJPE, PA-MPJPE and contact F1, each the mean over the N samples.
    pub mean_mpjpe_cm: f64,
    pub mean_pa_mpjpe_cm: f64,
    pub mean_f1: f64,
    /// Mean distance between the same joint of two of a clip's samples
    /// (cm), averaged over joints, frames, sample pairs and clips; 0 for
    /// a deterministic method.
    pub diversity_cm: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsFile {
    pub preset: String,
    pub split: String,
    /// "test" or "val".
    #[serde(default)]
    pub part: String,
    pub results: Vec<SettingResult>,
}

impl MetricsFile {
    pub const FILE: &'static str = "metrics.json";

    pub fn read(path: &Path) -> anyhow::Result<MetricsFile> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        write_atomic(path, text.as_bytes())
    }

    /// The markdown table of `results`.
    pub fn table(&self) -> String {
        markdown_table(&self.results)
    }
}

/// Rows = methods (first-seen order); column groups = the (setting,
/// variant) pairs present, in the paper's order (forecast before interp,
/// hand before nohand), each with MPJPE / PA-MPJPE (cm, lower is better)
/// and contact F1 (higher is better). Missing cells are "–".
pub fn markdown_table(results: &[SettingResult]) -> String {
    let mut methods: Vec<&str> = Vec::new();
    for r in results {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let mut groups: Vec<(Setting, Variant)> = Vec::new();
    for s in [Setting::Forecast, Setting::Interp] {
        for v in [Variant::Hand, Variant::NoHand] {
            if results
                .iter()
                .any(|r| r.setting == s.name() && r.variant == v.name())
            {
                groups.push((s, v));
            }
        }
    }
    let mut out = String::from("| Method |");
    for (s, v) in &groups {
        let name = format!("{} {}", s.name(), v.name());
        out.push_str(&format!(
            " {name} MPJPE ↓ | {name} PA-MPJPE ↓ | {name} F1 ↑ |"
        ));
    }
    out.push_str("\n|---|");
    for _ in &groups {
        out.push_str("---:|---:|---:|");
    }
    out.push('\n');
    for m in methods {
        out.push_str(&format!("| {m} |"));
        for (s, v) in &groups {
            match results
                .iter()
                .find(|r| r.method == m && r.setting == s.name() && r.variant == v.name())
            {
                Some(r) => out.push_str(&format!(
                    " {:.2} | {:.2} | {:.3} |",
                    r.mpjpe_cm, r.pa_mpjpe_cm, r.f1
                )),
                None => out.push_str(" – | – | – |"),
            }
        }
        out.push('\n');
    }
    if results.iter().any(|r| r.multi.is_some()) {
        out.push('\n');
        out.push_str(&samples_table(results));
    }
    out
}

/// The multi-sample figures, one row per (method, setting, variant) that
/// has them: best-of-N and mean-of-N next to the deterministic MPJPE.
fn samples_table(results: &[SettingResult]) -> String {
    let mut out = String::from(
        "| Method | Setting | N | MPJPE ↓ | best-of-N MPJPE ↓ | mean MPJPE ↓ | \
         mean PA-MPJPE ↓ | mean F1 ↑ | diversity (cm) |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in results {
        let Some(m) = &r.multi else { continue };
        let n = if m.drawn {
            m.samples.to_string()
        } else {
            format!("{} (deterministic)", m.samples)
        };
        out.push_str(&format!(
            "| {} | {} {} | {n} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} |\n",
            r.method,
            r.setting,
            r.variant,
            r.mpjpe_cm,
            m.best_of_n_mpjpe_cm,
            m.mean_mpjpe_cm,
            m.mean_pa_mpjpe_cm,
            m.mean_f1,
            m.diversity_cm
        ));
    }
    out
}
