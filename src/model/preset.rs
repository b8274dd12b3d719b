//! Model and optimiser presets (SPEC §4): `paper`, `small` (the default on
//! CPU/lavapipe) and `tiny` (tests).

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    pub name: String,
    /// Transformer width D of InterCode, InterPred and HCTFormer.
    pub d_model: usize,
    /// Codes per quantizer, K.
    pub codebook_size: usize,
    /// Residual quantizers, Q.
    pub quantizers: usize,
    /// Frames per clip, T.
    pub frames: usize,
    /// Width of the Indexer (512 in the official code).
    pub indexer_width: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub weight_decay: f64,
    /// How the per-frame query tables of InterCode's decoder, InterPred and
    /// HCTFormer start (the Indexer's (quantizer, frame) queries stay randn).
    #[serde(default)]
    pub query_init: super::decoder::QueryInit,
    /// Add a frame encoding to the per-frame memory of InterCode's decoder
    /// and InterPred (`decoder::MemoryPositions`).
    #[serde(default = "yes")]
    pub memory_positions: bool,
    /// Add a linear readout of the clip's mean code to InterCode's decoder
    /// output (`decoder::CodeReadout`; off by default).
    #[serde(default)]
    pub code_readout: bool,
    /// Temperature of InterCode's Gumbel code choice in training (0:
    /// argmin). The official 0.5 was set at D = 512, where squared
    /// distances are 4x larger than at D = 128; `GumbelTau::Scaled` keeps
    /// the noise-to-distance ratio by 0.5 · D / 512.
    #[serde(default = "official_tau")]
    pub gumbel_tau: f32,
    /// Which batch rows InterCode's dead codes are reset to (ours: random
    /// rows; `benchmark` takes the official first K rows).
    #[serde(default)]
    pub dead_code_reset: crate::ops::vq_ema::DeadCodeReset,
    /// What the contact module takes for a missing contact point (ours: a
    /// learned output vector; `benchmark` takes the official input volume).
    #[serde(default)]
    pub contact_unknown: super::contact_module::ContactUnknown,
    /// How the contact module's heatmap is made (ours: one Gaussian at the
    /// contact point; `benchmark` takes the official sum over every contact
    /// vertex).
    #[serde(default)]
    pub contact_volume: super::contact_module::ContactVolume,
    /// Which image features InterCode's decoder reads in its own training
    /// (ours: the first frame's; `benchmark` takes the official per-frame
    /// ones where the data has them).
    #[serde(default)]
    pub intercode_images: super::inputs::InterCodeImages,
    /// Where the stages after InterCode take the interpolation setting's goal
    /// image (ours: a slot of its own; `benchmark` takes the official sum).
    #[serde(default)]
    pub goal_input: super::inputs::GoalInput,
    /// The conditioning the models train on: all four settings in one model
    /// (ours) or one setting per model (the official code).
    #[serde(default)]
    pub trained_for: super::inputs::TrainedFor,
    /// HCTDiff's denoiser (MDM's transformer encoder).
    #[serde(default)]
    pub hctdiff: DenoiserShape,
    /// DDIM steps of the diffusion methods' sampling at prediction (50,
    /// the default; the demo takes fewer to keep its time).
    #[serde(default = "ddim_steps")]
    pub sampling_steps: usize,
}

/// The sampling steps of a preset that does not name them.
pub const DEFAULT_SAMPLING_STEPS: usize = 50;

fn ddim_steps() -> usize {
    DEFAULT_SAMPLING_STEPS
}

/// The size of HCTDiff's transformer-encoder denoiser.
///
/// Scaling rule: MDM's defaults (8 layers, 4 heads, latent 512, FFN 1024)
/// at the paper preset; the other presets scale the widths as they scale
/// the other models' D (latent = `d_model`, FFN = 2 × latent, MDM's ratio)
/// and keep the depth and the heads, as HCTFormer keeps its 4 layers and 4
/// heads; tiny also cuts the depth to 2, as it cuts Q from 6 to 2, so tests
/// stay fast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DenoiserShape {
    /// Transformer encoder layers.
    pub layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// The latent width.
    pub latent: usize,
    /// The feed-forward width.
    pub ffn: usize,
}

impl Default for DenoiserShape {
    /// MDM's defaults.
    fn default() -> Self {
        DenoiserShape {
            layers: 8,
            heads: 4,
            latent: 512,
            ffn: 1024,
        }
    }
}

fn yes() -> bool {
    true
}

fn official_tau() -> f32 {
    super::rvq::TRAIN_TAU
}

/// How `Preset::gumbel_tau` is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GumbelTau {
    /// 0.5, the official `--sample_codebook_temp` (set for D = 512).
    Official,
    /// 0.5 · D / 512: the official ratio of noise to squared distance at
    /// another width D.
    Scaled,
    /// A given temperature (0: argmin).
    Value(f32),
}

impl GumbelTau {
    /// `official`, `scaled` or a number in [0, 10].
    pub fn parse(s: &str) -> anyhow::Result<GumbelTau> {
        match s {
            "official" => Ok(GumbelTau::Official),
            "scaled" => Ok(GumbelTau::Scaled),
            other => match other.parse::<f32>() {
                Ok(v) if (0.0..=10.0).contains(&v) => Ok(GumbelTau::Value(v)),
                _ => anyhow::bail!(
                    "--gumbel-tau {other:?}: expected official, scaled or a number in [0, 10]"
                ),
            },
        }
    }

    /// The temperature at width `d_model`.
    pub fn at(self, d_model: usize) -> f32 {
        match self {
            GumbelTau::Official => super::rvq::TRAIN_TAU,
            GumbelTau::Scaled => super::rvq::TRAIN_TAU * d_model as f32 / 512.0,
            GumbelTau::Value(v) => v,
        }
    }
}

impl Preset {
    pub fn paper() -> Preset {
        Preset {
            name: "paper".into(),
            d_model: 512,
            codebook_size: 512,
            quantizers: 6,
            frames: 30,
            indexer_width: 512,
            batch_size: 512,
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.99,
            weight_decay: 0.0,
            query_init: super::decoder::QueryInit::Sinusoidal,
            memory_positions: true,
            code_readout: false,
            gumbel_tau: super::rvq::TRAIN_TAU,
            dead_code_reset: crate::ops::vq_ema::DeadCodeReset::Random,
            contact_unknown: super::contact_module::ContactUnknown::Features,
            contact_volume: super::contact_module::ContactVolume::Centroid,
            intercode_images: super::inputs::InterCodeImages::First,
            goal_input: super::inputs::GoalInput::Slot,
            trained_for: super::inputs::TrainedFor::All,
            hctdiff: DenoiserShape::default(),
            sampling_steps: DEFAULT_SAMPLING_STEPS,
        }
    }

    pub fn small() -> Preset {
        Preset {
            name: "small".into(),
            d_model: 128,
            codebook_size: 128,
            quantizers: 6,
            frames: 30,
            indexer_width: 128,
            batch_size: 32,
            // OUR CHOICE: 1e-3, not the paper's 3e-4 (set for batch 512 and
            // 50 epochs): at batch 32 and a few hundred steps it trained
            // HCTFormer to 5.32 cm val MPJPE against 6.28 (600 steps, seed-0
            // demo world; docs/model-diagnosis.md).
            lr: 1e-3,
            hctdiff: DenoiserShape {
                latent: 128,
                ffn: 256,
                ..DenoiserShape::default()
            },
            ..Preset::paper()
        }
    }

    pub fn tiny() -> Preset {
        Preset {
            name: "tiny".into(),
            d_model: 32,
            codebook_size: 32,
            quantizers: 2,
            frames: 8,
            indexer_width: 32,
            batch_size: 8,
            hctdiff: DenoiserShape {
                layers: 2,
                heads: 4,
                latent: 32,
                ffn: 64,
            },
            ..Preset::paper()
        }
    }

    pub fn by_name(name: &str) -> anyhow::Result<Preset> {
        match name {
            "paper" => Ok(Preset::paper()),
            "small" => Ok(Preset::small()),
            "tiny" => Ok(Preset::tiny()),
            other => anyhow::bail!("unknown preset {other:?}: expected paper, small or tiny"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::GumbelTau;

    #[test]
    fn gumbel_tau_parses_and_scales_with_the_width() {
        assert_eq!(GumbelTau::parse("official").unwrap().at(128), 0.5);
        assert_eq!(GumbelTau::parse("scaled").unwrap().at(128), 0.125);
        assert_eq!(GumbelTau::parse("scaled").unwrap().at(512), 0.5);
        assert_eq!(GumbelTau::parse("0").unwrap().at(128), 0.0);
        for bad in ["", "hot", "-1", "11", "nan"] {
            let e = GumbelTau::parse(bad).unwrap_err().to_string();
            assert!(e.contains("--gumbel-tau"), "{bad}: {e}");
        }
    }
}
