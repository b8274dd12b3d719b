//! The two scenes of the synthetic world: where the (head-mounted) camera
//! sits relative to the table, its field of view, and the appearance
//! (background, table colour, lighting). Both are egocentric: the camera is
//! above and in front of the table, looking down at the object, and drifts
//! slowly over a clip while following the hand.

use glam::Vec3;

/// One scene. World axes: x right, y away from the viewer, z up; the table
/// top is z = 0 around the origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneSpec {
    pub name: &'static str,
    /// Nominal eye position relative to the object (metres).
    pub eye_offset: Vec3,
    /// Focal length as a fraction of the image width (fx = fy = f · W).
    pub focal: f32,
    /// Linear RGB.
    pub background: [f32; 3],
    pub table_color: [f32; 3],
    pub ambient: f32,
    pub diffuse: f32,
    /// Per-clip jitter of the eye position (uniform ± this, metres).
    pub eye_jitter: f32,
    /// Largest camera drift over a clip (metres).
    pub drift: f32,
}

pub const SCENE_SPECS: [SceneSpec; 2] = [
    SceneSpec {
        name: "kitchen counter",
        eye_offset: Vec3::new(0.0, -0.40, 0.42),
        focal: 0.95,
        background: [0.80, 0.76, 0.70],
        table_color: [0.55, 0.40, 0.27],
        ambient: 0.35,
        diffuse: 0.65,
        eye_jitter: 0.03,
        drift: 0.04,
    },
    SceneSpec {
        name: "workshop bench",
        eye_offset: Vec3::new(0.10, -0.46, 0.34),
        focal: 0.80,
        background: [0.40, 0.46, 0.55],
        table_color: [0.62, 0.64, 0.66],
        ambient: 0.22,
        diffuse: 0.90,
        eye_jitter: 0.03,
        drift: 0.05,
    },
];

/// The table: a slab under the objects (extent x, y, thickness), drawn in
/// image renders only (the object masks the data engine reads are the
/// object alone).
pub const TABLE_SIZE: [f32; 3] = [1.6, 1.2, 0.02];
