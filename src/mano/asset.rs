//! The MANO asset file (SPEC §3): a safetensors file with MANO's own keys and
//! shapes, in metres. `ManoAsset::load` checks everything a broken or
//! mis-converted file can get wrong and names the file, the tensor and what
//! was expected; `save` writes f32 floats and i32 integers (root parent −1).
//!
//! | key                | shape          | dtype                       |
//! |--------------------|----------------|-----------------------------|
//! | `v_template`       | (778, 3)       | float                       |
//! | `shapedirs`        | (778, 3, 10)   | float                       |
//! | `posedirs`         | (778, 3, 135)  | float                       |
//! | `J_regressor`      | (16, 778)      | float, dense                |
//! | `weights`          | (778, 16)      | float, rows sum to 1        |
//! | `kintree_parents`  | (16)           | integer, root −1 (or 2³²−1) |
//! | `faces`            | (1538, 3)      | integer, ids < 778          |
//! | `hands_components` | (45, 45)       | float, optional             |
//! | `hands_mean`       | (45)           | float, optional             |
//!
//! Floats may be f16, bf16, f32 or f64 (read as f32); integers any of
//! i8..i64 / u8..u64. Other tensors in the file are ignored.

use std::sync::Arc;

use crate::ops::lbs::{ManoArrays, ManoModel};
use crate::runtime::Context;

// Reading, validating and writing asset files (`load`, `from_bytes`,
// `validate`, `to_bytes`, `save`) needs anyhow: the `models` feature.
#[cfg(feature = "models")]
mod file;

/// Triangles of the MANO mesh.
pub const NUM_FACES: usize = 1538;
/// Axis-angle dimensions of the 15 finger joints (the PCA pose space).
pub const NUM_HAND_POSE: usize = 45;
/// How far a row of `weights` may sum from 1.
pub const WEIGHT_SUM_TOLERANCE: f32 = 1e-3;

/// A MANO hand model as stored on disk: the skinning arrays, the triangles
/// and MANO's optional PCA pose basis.
#[derive(Clone, Debug, PartialEq)]
pub struct ManoAsset {
    pub arrays: ManoArrays,
    /// `[1538]` triangles of vertex ids, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// [45, 45] PCA components of the finger pose (rows are components).
    pub hands_components: Option<Vec<f32>>,
    /// `[45]` mean finger pose of the PCA space.
    pub hands_mean: Option<Vec<f32>>,
}

impl From<ManoAsset> for ManoArrays {
    fn from(asset: ManoAsset) -> ManoArrays {
        asset.arrays
    }
}

impl ManoAsset {
    /// The device model for `ops::lbs`.
    pub fn model(&self, ctx: &Arc<Context>) -> crate::Result<ManoModel> {
        ManoModel::new(ctx, self.arrays.clone())
    }
}
