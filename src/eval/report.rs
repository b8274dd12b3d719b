//! `report.md`: the results table, loss curves, Figure-6-style renders and
//! a dataset / timing summary of a pipeline run, written atomically. Paths
//! in the report are relative to the report's folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::tensor_io::write_atomic;

use super::MetricsFile;

/// What one trained stage contributes to the report.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageLine {
    pub model: String,
    pub steps: u64,
    pub epochs: u64,
    pub seconds: f64,
    /// Why training stopped ("epochs", "step limit", "time budget", "skipped").
    pub stop: String,
    pub final_train: Option<f32>,
    pub best: Option<f32>,
    /// The loss-curve PNG, relative to the report folder.
    pub loss_png: Option<String>,
}

#[derive(Clone, Debug, Default)]
pub struct Report {
    pub title: String,
    /// Free lines about the dataset (clips, frames, split sizes, path).
    pub dataset: Vec<String>,
    pub stages: Vec<StageLine>,
    /// One per evaluated split.
    pub metrics: Vec<MetricsFile>,
    /// (heading, markdown body) sections printed after the results.
    pub sections: Vec<(String, String)>,
    /// (caption, PNG path relative to the report folder).
    pub renders: Vec<(String, String)>,
    /// Timing and budget notes.
    pub notes: Vec<String>,
}

fn opt(v: Option<f32>) -> String {
    v.map_or("–".into(), |v| format!("{v:.4}"))
}

impl Report {
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# {}\n", self.title);
        for m in &self.metrics {
            let _ = writeln!(
                s,
                "## Results: {} split, {} part, preset {}\n",
                m.split,
                if m.part.is_empty() { "test" } else { &m.part },
                m.preset
            );
            let _ = writeln!(
                s,
                "MPJPE and PA-MPJPE in cm over 21 keypoints and all frames (PA: one similarity \
                 per clip trajectory); contact F1 micro-averaged at sigmoid > 0.5. \
                 {} clips.\n",
                m.results.first().map_or(0, |r| r.clips)
            );
            s.push_str(&m.table());
            s.push('\n');
        }
        for (heading, body) in &self.sections {
            let _ = writeln!(s, "## {heading}\n\n{}\n", body.trim_end());
        }
        if !self.stages.is_empty() {
            s.push_str("## Training\n\n| Stage | Steps | Epochs | Time (s) | Stopped by | Last train loss | Best selection loss |\n|---|---:|---:|---:|---|---:|---:|\n");
            for st in &self.stages {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {:.1} | {} | {} | {} |",
                    st.model,
                    st.steps,
                    st.epochs,
                    st.seconds,
                    st.stop,
                    opt(st.final_train),
                    opt(st.best)
                );
            }
            s.push('\n');
            for st in &self.stages {
                if let Some(p) = &st.loss_png {
                    let _ = writeln!(
                        s,
                        "{} loss (light blue: per step, blue: moving mean, red: validation):\n\n![{} loss]({p})\n",
                        st.model, st.model
                    );
                }
            }
        }
        if !self.renders.is_empty() {
            s.push_str("## Predictions\n\nEach picture: frames t = 5, 15, 25 (scaled to T); per frame the camera view, a side view and the contact map (red) on the flat hand seen from the palm. Top row: prediction; bottom row: ground truth.\n\n");
            for (caption, path) in &self.renders {
                let _ = writeln!(s, "{caption}\n\n![{caption}]({path})\n");
            }
        }
        if !self.dataset.is_empty() {
            s.push_str("## Dataset\n\n");
            for l in &self.dataset {
                let _ = writeln!(s, "- {l}");
            }
            s.push('\n');
        }
        if !self.notes.is_empty() {
            s.push_str("## Timing and budgets\n\n");
            for l in &self.notes {
                let _ = writeln!(s, "- {l}");
            }
            s.push('\n');
        }
        s
    }

    /// Writes `dir/report.md` atomically; returns its path.
    pub fn write(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        let path = dir.join("report.md");
        write_atomic(&path, self.markdown().as_bytes())?;
        Ok(path)
    }
}
