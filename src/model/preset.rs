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
}

fn yes() -> bool {
    true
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
