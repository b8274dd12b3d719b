//! Per-quantizer diagnostics of the Indexer: on a part of a split, each
//! quantizer's top-1 accuracy and cross-entropy against the codes the frozen
//! InterCode encoder assigns, beside two baselines that know only how often
//! each code occurs on the train clips:
//! - the marginal entropy of the quantizer's train codes, and
//! - the cross-entropy on the scored part of that frequency predictor
//!   (add-one smoothed).
//!
//! ln K is no yardstick: when a layer uses 8 of its codes, a CE of 3.6 nats
//! can be barely better than the code frequencies.

use serde::Serialize;

use crate::autograd::Tape;
use crate::data::Dataset;
use crate::nn::Mode;
use crate::runtime::Result;

use super::indexer::IndexerNet;
use super::inputs::Choices;
use super::intercode::InterCode;
use super::Conditioning;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QuantizerStats {
    pub quantizer: usize,
    /// Top-1 accuracy of the Indexer's argmax on the scored part.
    pub accuracy: f64,
    /// The Indexer's mean cross-entropy (nats) on the scored part.
    pub cross_entropy: f64,
    /// Entropy (nats) of the quantizer's code frequencies on the train clips.
    pub marginal_entropy: f64,
    /// Cross-entropy on the scored part of the train frequencies.
    pub frequency_cross_entropy: f64,
    /// Codes that occur on the train clips, of K.
    pub codes_used: usize,
}

/// The statistics of every quantizer, scoring `clips` under `cond`.
pub fn quantizer_stats(
    intercode: &mut InterCode,
    indexer: &IndexerNet,
    data: &Dataset,
    train: &[u32],
    clips: &[u32],
    batch_size: usize,
    cond: Conditioning,
) -> Result<Vec<QuantizerStats>> {
    let (q, k) = (indexer.preset.quantizers, indexer.preset.codebook_size);
    let mut counts = vec![vec![0u64; k]; q];
    for batch in data.batches(train, batch_size, None, false) {
        for (layer, codes) in intercode.encoder_codes(&batch)?.iter().enumerate() {
            for c in codes.to_vec_u32()? {
                counts[layer][c as usize] += 1;
            }
        }
    }
    let totals: Vec<u64> = counts.iter().map(|c| c.iter().sum()).collect();
    let mut correct = vec![0u64; q];
    let mut ce = vec![0.0f64; q];
    let mut freq_ce = vec![0.0f64; q];
    let mut rows = vec![0u64; q];
    for batch in data.batches(clips, batch_size, None, false) {
        let codes: Vec<Vec<u32>> = intercode
            .encoder_codes(&batch)?
            .iter()
            .map(|c| c.to_vec_u32())
            .collect::<Result<_>>()?;
        let choices = Choices::fixed(batch.len(), cond);
        let tape = Tape::new();
        let p = indexer.store.bind(&tape);
        let logits = tape
            .no_grad(|| indexer.logits(&p, &tape, &batch, &choices, &mut Mode::eval()))?
            .value
            .to_vec()?;
        let t = batch.frames;
        for b in 0..batch.len() {
            for (layer, layer_codes) in codes.iter().enumerate() {
                let n = totals[layer];
                for f in 0..t {
                    let row = &logits[((b * q + layer) * t + f) * k..][..k];
                    let label = layer_codes[b * t + f] as usize;
                    let max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                    let lse = max as f64
                        + row
                            .iter()
                            .map(|&x| ((x - max) as f64).exp())
                            .sum::<f64>()
                            .ln();
                    ce[layer] += lse - row[label] as f64;
                    let argmax = row
                        .iter()
                        .enumerate()
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .map(|(i, _)| i)
                        .unwrap_or(0);
                    correct[layer] += (argmax == label) as u64;
                    let pf = (counts[layer][label] + 1) as f64 / (n + k as u64) as f64;
                    freq_ce[layer] -= pf.ln();
                    rows[layer] += 1;
                }
            }
        }
    }
    Ok((0..q)
        .map(|layer| {
            let n = totals[layer];
            let marginal = counts[layer]
                .iter()
                .filter(|&&c| c > 0)
                .map(|&c| {
                    let p = c as f64 / n.max(1) as f64;
                    -p * p.ln()
                })
                .sum();
            let r = rows[layer].max(1) as f64;
            QuantizerStats {
                quantizer: layer,
                accuracy: correct[layer] as f64 / r,
                cross_entropy: ce[layer] / r,
                marginal_entropy: marginal,
                frequency_cross_entropy: freq_ce[layer] / r,
                codes_used: counts[layer].iter().filter(|&&c| c > 0).count(),
            }
        })
        .collect())
}

/// A markdown table of the statistics.
pub fn stats_table(stats: &[QuantizerStats], k: usize) -> String {
    let mut s = format!(
        "| quantizer | accuracy | CE (nats) | train-frequency CE | marginal entropy | codes used of {k} |\n\
         |---:|---:|---:|---:|---:|---:|\n"
    );
    for q in stats {
        s.push_str(&format!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {} |\n",
            q.quantizer,
            q.accuracy,
            q.cross_entropy,
            q.frequency_cross_entropy,
            q.marginal_entropy,
            q.codes_used
        ));
    }
    s
}
