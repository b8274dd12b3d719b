//! The loss history of a training run: one record per optimisation step
//! (train terms) and one per validation (val total and terms), kept in
//! `history.json` beside the checkpoints so a resumed run continues the
//! same curves, and exported as `loss.csv`.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use crate::model::StepReport;
use crate::tensor_io::write_atomic;

/// One training step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// 1-based optimisation step.
    pub step: u64,
    /// 0-based epoch the step belongs to.
    pub epoch: u64,
    pub lr: f64,
    pub total: f32,
    pub terms: Vec<(String, f32)>,
    /// (usage, perplexity) per quantizer.
    pub codebook: Vec<(f32, f32)>,
}

/// One validation pass, after `step` steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValRecord {
    pub step: u64,
    pub epoch: u64,
    /// Clip-weighted mean over the val part.
    pub total: f32,
    pub terms: Vec<(String, f32)>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossHistory {
    pub train: Vec<StepRecord>,
    pub val: Vec<ValRecord>,
}

impl StepRecord {
    pub fn new(step: u64, epoch: u64, lr: f64, r: &StepReport) -> StepRecord {
        StepRecord {
            step,
            epoch,
            lr,
            total: r.total,
            terms: r.terms.clone(),
            codebook: r.codebook.iter().map(|c| (c.usage, c.perplexity)).collect(),
        }
    }
}

impl LossHistory {
    pub const FILE: &'static str = "history.json";

    pub fn read(path: &Path) -> anyhow::Result<LossHistory> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the loss history {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("parsing the loss history {}", path.display()))
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string(self)?;
        write_atomic(path, text.as_bytes())
    }

    /// Drops records after `step` (a history written after the checkpoint
    /// a run resumes from).
    pub fn truncate_to(&mut self, step: u64) {
        self.train.retain(|r| r.step <= step);
        self.val.retain(|r| r.step <= step);
    }

    /// Lowest val total so far, with its step.
    pub fn best_val(&self) -> Option<(u64, f32)> {
        self.val
            .iter()
            .filter(|v| v.total.is_finite())
            .min_by(|a, b| a.total.total_cmp(&b.total))
            .map(|v| (v.step, v.total))
    }

    /// Names of the train terms, in first-seen order.
    pub fn term_names(&self) -> Vec<String> {
        let mut seen = BTreeSet::new();
        let mut names = Vec::new();
        for r in &self.train {
            for (n, _) in &r.terms {
                if seen.insert(n.clone()) {
                    names.push(n.clone());
                }
            }
        }
        names
    }

    /// `step,epoch,lr,train_total,train_<term>...,val_total`: one row per
    /// train step; val_total is filled on the rows of the steps a
    /// validation followed, and empty elsewhere.
    pub fn to_csv(&self) -> String {
        let names = self.term_names();
        let mut out = String::from("step,epoch,lr,train_total");
        for n in &names {
            out.push_str(&format!(",train_{n}"));
        }
        out.push_str(",val_total\n");
        for r in &self.train {
            out.push_str(&format!("{},{},{},{}", r.step, r.epoch, r.lr, r.total));
            for n in &names {
                match r.terms.iter().find(|(k, _)| k == n) {
                    Some((_, v)) => out.push_str(&format!(",{v}")),
                    None => out.push(','),
                }
            }
            match self.val.iter().find(|v| v.step == r.step) {
                Some(v) => out.push_str(&format!(",{}\n", v.total)),
                None => out.push_str(",\n"),
            }
        }
        out
    }

    pub fn write_csv(&self, path: &Path) -> anyhow::Result<()> {
        write_atomic(path, self.to_csv().as_bytes())
    }
}
