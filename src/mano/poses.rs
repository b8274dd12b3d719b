//! Named hand poses for tests, demos and renders: MANO axis-angle `[48]`
//! (3 global orientation + 15 joints × 3, joints in MANO order), radians,
//! in MANO's frame (fingers −x, palm −y, thumb +z). Zero global
//! orientation throughout.
//!
//! Finger flexion is a rotation about `finger direction × (−y)` (close to
//! +z; tilted for the splayed ring and pinky). The angles were fitted on the
//! procedural hand (`procedural::right_hand`): in `FIST` and `POINT` each
//! curled fingertip rests on the palm (MCP/PIP/DIP ≈ 80°/100°/65°) and the
//! thumb lies across the curled fingers; in `PINCH` the index (≈ 58°/78°/46°)
//! and thumb tips meet about 8 mm apart, the other fingers relaxed.

/// The flat hand (MANO's zero pose).
pub const FLAT: [f32; 48] = [0.0; 48];

/// Every name with its pose, for command lines and tests.
pub const ALL: [(&str, &[f32; 48]); 4] = [
    ("flat", &FLAT),
    ("fist", &FIST),
    ("pinch", &PINCH),
    ("point", &POINT),
];

/// The pose called `name` (flat, fist, pinch, point).
pub fn by_name(name: &str) -> Option<&'static [f32; 48]> {
    ALL.iter().find(|(n, _)| *n == name).map(|(_, p)| *p)
}

/// A closed fist, thumb across the index and middle fingers.
pub const FIST: [f32; 48] = [
    0.0, 0.0, 0.0, // global orientation
    0.0974, 0.0, 1.3929, // index1
    0.1217, 0.0, 1.7411, // index2
    0.0791, 0.0, 1.1317, // index3
    -0.1459, 0.0, 1.3886, // middle1
    -0.1824, 0.0, 1.7358, // middle2
    -0.1186, 0.0, 1.1282, // middle3
    -0.5692, 0.0, 1.1671, // pinky1
    -0.7115, 0.0, 1.4589, // pinky2
    -0.4625, 0.0, 0.9483, // pinky3
    -0.3344, 0.0, 1.3412, // ring1
    -0.418, 0.0, 1.6766, // ring2
    -0.2717, 0.0, 1.0898, // ring3
    0.0001, -0.9863, 0.3834, // thumb1
    -0.0881, 0.1298, -0.0746, // thumb2
    -0.0418, 0.0616, -0.0354, // thumb3
];

/// Thumb and index tips together, the other fingers relaxed.
pub const PINCH: [f32; 48] = [
    0.0, 0.0, 0.0, // global orientation
    0.0563, 0.0, 0.8057, // index1
    0.0751, 0.0, 1.0743, // index2
    0.0438, 0.0, 0.6267, // index3
    -0.0365, 0.0, 0.3472, // middle1
    -0.0456, 0.0, 0.4339, // middle2
    -0.0274, 0.0, 0.2604, // middle3
    -0.1913, 0.0, 0.3922, // pinky1
    -0.2295, 0.0, 0.4706, // pinky2
    -0.1148, 0.0, 0.2353, // pinky3
    -0.1056, 0.0, 0.4234, // ring1
    -0.1267, 0.0, 0.508, // ring2
    -0.0633, 0.0, 0.254, // ring3
    0.4, -0.3136, 0.16, // thumb1
    0.1769, -0.2609, 0.1499, // thumb2
    0.1001, -0.1477, 0.0849, // thumb3
];

/// The index finger straight, the others curled, thumb across the middle finger.
pub const POINT: [f32; 48] = [
    0.0, 0.0, 0.0, // global orientation
    0.0, 0.0, 0.0, // index1
    0.0, 0.0, 0.0, // index2
    0.0, 0.0, 0.0, // index3
    -0.1459, 0.0, 1.3886, // middle1
    -0.1824, 0.0, 1.7358, // middle2
    -0.1186, 0.0, 1.1282, // middle3
    -0.5692, 0.0, 1.1671, // pinky1
    -0.7115, 0.0, 1.4589, // pinky2
    -0.4625, 0.0, 0.9483, // pinky3
    -0.3344, 0.0, 1.3412, // ring1
    -0.418, 0.0, 1.6766, // ring2
    -0.2717, 0.0, 1.0898, // ring3
    0.0, -1.1044, 0.3602, // thumb1
    -0.0938, 0.1383, -0.0795, // thumb2
    -0.0436, 0.0643, -0.0369, // thumb3
];
