//! MANO hand assets (SPEC §3): the safetensors asset format (`asset`), the
//! bundled procedurally generated right hand (`procedural`), and a few
//! named poses (`poses`). Skinning itself is `ops::lbs`.
//!
//! Conventions (shared with the official MANO right hand): metres; fingers
//! along −x, palm facing −y, thumb on the +z side; zero pose is the flat
//! hand; axis-angle pose of 48 = 3 global + 15 joints × 3, joints in MANO's
//! order (wrist, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3).

pub mod asset;
pub mod poses;
pub mod procedural;

use std::path::Path;

pub use asset::ManoAsset;

/// The asset at `path` (e.g. a converted MANO_RIGHT), or the bundled
/// procedural right hand when `path` is None.
pub fn load_or_procedural(path: Option<&Path>) -> anyhow::Result<ManoAsset> {
    match path {
        Some(p) => ManoAsset::load(p),
        None => Ok(procedural::right_hand()),
    }
}
