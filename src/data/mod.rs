//! Data (SPEC §5): the on-disk dataset format, its validating reader and
//! atomic writer, the four generalisation splits and host batching.
//!
//! A dataset is a directory:
//!
//! ```text
//! manifest.json            format, version, T, feature dims, clip count,
//!                          shard list (clip range, byte length, FNV-1a 64),
//!                          taxonomy names, splits, free-form metadata
//! shard-00000.safetensors  tensors of clips [first_clip, first_clip + N)
//! shard-00001.safetensors  ...
//! ```
//!
//! Per shard, N clips of T frames (names and layouts are the contract; see
//! `dataset::TENSORS`):
//!
//! | tensor                  | shape                | dtype | values          |
//! |-------------------------|----------------------|-------|-----------------|
//! | `trajectory`            | (N, T, 70)           | F32   | finite          |
//! | `contacts`              | (N, T, 778)          | U8    | 0 / 1           |
//! | `contact_points`        | (N, T, 3)            | F32   | finite, metres  |
//! | `image_features`        | (N, 768)             | F32   | finite          |
//! | `image_features_nohand` | (N, 768)             | F32   | finite          |
//! | `goal_features`         | (N, 768)             | F32   | finite          |
//! | `goal_features_nohand`  | (N, 768)             | F32   | finite          |
//! | `text_features`         | (N, 512)             | F32   | finite          |
//! | `action_id`             | (N)                  | U32   | < #actions      |
//! | `object_id`             | (N)                  | U32   | < #objects      |
//! | `task_id`               | (N)                  | U32   | < #tasks, and the task's (object, action) is the clip's |
//! | `scene_id`              | (N)                  | U32   | < #scenes       |
//! | `hand_visible`          | (N)                  | U8    | 0 / 1           |
//! | `frame_features`        | (N, T, 768)          | F32   | finite; only where the manifest's `frame_features` is true |
//!
//! 70, 778, 768 and 512 are the defaults of `FeatureDims` (SPEC §4) and are
//! recorded in the manifest; the reader checks shards against the manifest.
//! Image and goal-image features come in a hand-visible and a hand-removed
//! variant (the paper's two evaluation settings; the goal image is the last
//! frame). `frame_features` (optional) holds every frame's own hand-visible
//! image features, which the official InterCode decoder reads in training
//! (docs/rvq.md deviation 2). Labels may also be stored as I32 (non-negative) and the u8
//! tensors as BOOL. Tensors with other names are ignored (room for
//! extensions). The trajectory and contact points are in the first frame's
//! camera frame.

use serde::{Deserialize, Serialize};

pub mod batch;
mod batch_file;
pub mod dataset;
pub mod engine;
pub mod manifest;
mod shuffle;
pub mod splits;
mod validate;
pub mod writer;

pub use batch::{Batches, ClipBatch};
pub use dataset::{read_shard, ClipColumns, Dataset};
pub use manifest::{fnv1a64, Manifest, ShardInfo, Task, Taxonomy, MANIFEST_FILE};
pub use splits::{make_splits, Split, SplitKind, Splits};
pub use writer::{DatasetSpec, DatasetWriter};

/// The `format` field of every manifest.
pub const FORMAT: &str = "latentact-dataset";
/// Current format version; readers accept this and older versions.
pub const VERSION: u32 = 1;

/// Per-frame and per-clip feature sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeatureDims {
    /// Trajectory vector per frame (SPEC §4: 70).
    pub pose: usize,
    /// MANO vertices, one contact label each (778).
    pub vertices: usize,
    /// Image (and goal-image) features (DeiT-B/16 CLS: 768).
    pub image: usize,
    /// Text features (CLIP ViT-B/32: 512).
    pub text: usize,
}

impl Default for FeatureDims {
    fn default() -> FeatureDims {
        FeatureDims {
            pose: 70,
            vertices: 778,
            image: 768,
            text: 512,
        }
    }
}

/// The taxonomy ids of a clip.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ClipLabels {
    pub action: u32,
    pub object: u32,
    /// An (object, action) pair of `Taxonomy::tasks`.
    pub task: u32,
    pub scene: u32,
}

/// One clip on the host (T frames).
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// [T, pose]
    pub trajectory: Vec<f32>,
    /// [T, vertices], 0 or 1.
    pub contacts: Vec<u8>,
    /// [T, 3]
    pub contact_points: Vec<f32>,
    /// `[image]`, first frame with the hand.
    pub image_features: Vec<f32>,
    /// `[image]`, first frame with the hand removed.
    pub image_features_nohand: Vec<f32>,
    /// `[image]`, goal (last) frame with the hand.
    pub goal_features: Vec<f32>,
    /// `[image]`, goal frame with the hand removed.
    pub goal_features_nohand: Vec<f32>,
    /// `[text]`
    pub text_features: Vec<f32>,
    pub labels: ClipLabels,
    pub hand_visible: bool,
    /// `[T, image]`, each frame with the hand, from that frame's camera; empty
    /// in a dataset without per-frame features (`Manifest::frame_features`).
    pub frame_features: Vec<f32>,
}
