// MANO sizes shared by the skinning kernels (lbs, lbs_backward).

const NJ: u32 = 16u;
const NB: u32 = 10u;
// Pose features padded to a multiple of 4 (135 + 1 zero).
const NF4: u32 = 34u;
