// Parameters of the 21-keypoint gather, forward (lbs's keypoints21) and
// backward (lbs_backward's keypoints21_backward).

struct KeypointParams {
    // Invocations: batch * 21 (forward), batch * (num_verts + 16) (backward).
    n: u32,
    num_verts: u32,
    _pad0: u32,
    _pad1: u32,
    // Source of keypoint k: joint k if < 16, else vertex k − 16 (21 used).
    source: array<vec4<u32>, 6>,
}

@group(0) @binding(0) var<uniform> kp: KeypointParams;

fn keypoint_source(k: u32) -> u32 {
    return kp.source[k / 4u][k % 4u];
}
