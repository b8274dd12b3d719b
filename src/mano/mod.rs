//! MANO hand assets (SPEC §3): the safetensors asset format (`asset`), the
//! bundled procedurally generated right hand (`procedural`), and a few
//! named poses (`poses`). Skinning itself is `ops::lbs`. Reading and writing
//! asset files needs the `models` feature; the rest is in the core.
//!
//! Conventions (shared with the official MANO right hand): metres; fingers
//! along −x, palm facing −y, thumb on the +z side; zero pose is the flat
//! hand; axis-angle pose of 48 = 3 global + 15 joints × 3, joints in MANO's
//! order (wrist, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3).

pub mod asset;
pub mod poses;
pub mod procedural;

pub use asset::ManoAsset;

/// The asset at `path` (e.g. a converted MANO_RIGHT), or the bundled
/// procedural right hand when `path` is None.
#[cfg(feature = "models")]
pub fn load_or_procedural(path: Option<&std::path::Path>) -> anyhow::Result<ManoAsset> {
    match path {
        Some(p) => ManoAsset::load(p),
        None => Ok(procedural::right_hand()),
    }
}

/// Skinning with the bundled procedural hand as a `kernel run`-style op
/// (`mano_lbs`: inputs pose [B, 48], betas [B, 10], trans [B, 3] → vertices,
/// joints). The registry's `lbs` takes the MANO arrays as inputs and reads
/// them back to build the model; this one needs no readback, so the web's
/// self-check can run it (web/src/lib.rs, examples/web_assets.rs).
pub fn procedural_lbs_op() -> crate::ops::registry::KernelOp {
    crate::ops::registry::KernelOp {
        name: "mano_lbs",
        about: "MANO skinning with the bundled procedural hand; inputs pose [B,48], betas [B,10], \
                trans [B,3] -> vertices, joints",
        run: |inputs, _attrs| {
            let op = "mano_lbs";
            let model = procedural::right_hand().model(&inputs.ctx)?;
            let out = model.forward(
                inputs.get(op, "pose")?,
                inputs.get(op, "betas")?,
                inputs.get(op, "trans")?,
            )?;
            Ok(vec![
                ("vertices".into(), out.vertices),
                ("joints".into(), out.joints),
            ])
        },
    }
}

/// A `kernel run` op by name, or `mano_lbs` ([`procedural_lbs_op`]): what the
/// web's self-check can call.
pub fn find_op(name: &str) -> Option<crate::ops::registry::KernelOp> {
    crate::op_table::find_forward(name).or_else(|| (name == "mano_lbs").then(procedural_lbs_op))
}
