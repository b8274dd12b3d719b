//! Layout of the 70-dim per-frame trajectory vector (SPEC §4), in the camera
//! frame of the first frame.

/// Axis-angle MANO pose: 3 global orient + 45 finger.
pub const POSE: std::ops::Range<usize> = 0..48;
/// The global orientation, the first 3 of `POSE`.
pub const GLOBAL_ORIENT: std::ops::Range<usize> = 0..3;
/// MANO shape.
pub const BETAS: std::ops::Range<usize> = 48..58;
/// Hand (MANO) translation in the first-frame camera frame, metres.
pub const HAND_TRANS: std::ops::Range<usize> = 58..61;
/// Camera rotation at frame t relative to frame 0: the first two rows of R.
pub const CAMERA_ROT6D: std::ops::Range<usize> = 61..67;
/// Camera translation at frame t relative to frame 0, metres.
pub const CAMERA_TRANS: std::ops::Range<usize> = 67..70;
/// Width of the vector.
pub const DIM: usize = 70;
/// The loss splits the vector at 61 (hand | camera).
pub const HAND_DIMS: usize = 61;

/// Skins `trajectory` (N frames × 70) with the bundled procedural hand:
/// vertices [N, 778, 3] and joints [N, 16, 3] on the device, without a
/// readback (the web's predict page and the native outputs it compares with).
pub fn skin_with_procedural_hand(
    ctx: &std::sync::Arc<crate::Context>,
    trajectory: &[f32],
) -> crate::Result<crate::ops::lbs::ManoOutput> {
    let frames = trajectory.len() / DIM;
    let cols = |r: std::ops::Range<usize>| -> Vec<f32> {
        trajectory
            .chunks_exact(DIM)
            .flat_map(|f| f[r.clone()].iter().copied())
            .collect()
    };
    let model = crate::mano::procedural::right_hand().model(ctx)?;
    let tensor = |r: std::ops::Range<usize>| {
        let width = r.len();
        crate::Tensor::from_slice(ctx, &cols(r), &[frames, width])
    };
    model.forward(&tensor(POSE)?, &tensor(BETAS)?, &tensor(HAND_TRANS)?)
}
