//! Simulating one clip of the synthetic world.
//!
//! Clip i draws everything from `HostRng(clip_seed(seed, i))`, so its
//! content depends on (seed, i) only. Steps:
//! 1. a task (object, action), a scene, an object size and a placement on
//!    the table, a hand shape (betas) and per-clip noise;
//! 2. the grasp: where the hand touches the object (side or top, by the
//!    action's grasp type) and the hand's orientation there; the hand is
//!    placed so the grasp's anchor point (palm centre, pinch point or
//!    index tip) sits on the object's surface;
//! 3. per frame, the action's motion primitive (`motion.rs`) moves the hand
//!    (and a carried object) and sets the finger closure; the egocentric
//!    camera drifts and follows the hand;
//! 4. the hand is skinned with the MANO model in the first-frame camera
//!    frame (the trajectory's frame); object masks are rendered from each
//!    frame's camera, the hand vertices are moved into that camera, and the
//!    data engine labels contacts; contact points are the centroids of the
//!    contact vertices in the first-frame frame;
//! 5. first and last frames are rendered in colour with and without the
//!    hand and mapped to features; the task text to text features.

use std::sync::Arc;

use glam::{Mat3, Mat4, Quat, Vec3};

use super::features::{text_features, ImageFeatureMap, IMAGE_SIZE};
use super::motion::{self, Pivot};
use super::scene::{SceneSpec, SCENE_SPECS, TABLE_SIZE};
use super::taxonomy::{self, Grasp, Shape, ACTIONS, OBJECTS, SIZE_RANGE};
use super::v2::{self, World};
use crate::data::engine::{DataEngine, EngineConfig};
use crate::data::{Clip, ClipLabels, Task};
use crate::mano::{poses, ManoAsset};
use crate::nn::HostRng;
use crate::ops::lbs::{ManoModel, NUM_BETAS, NUM_VERTS, POSE_DIM};
use crate::render::{
    Camera, Image, Intrinsics, Mesh, Primitive, Rasterizer, RenderOptions, HAND_COLOR,
};
use crate::runtime::{Context, Tensor};

/// Side of the square object masks the data engine labels from.
pub const LABEL_SIZE: u32 = 128;
/// Segments around curved object primitives (coarse is enough at 128 px).
const OBJECT_SEGMENTS: u32 = 20;
/// Fewest hand pixels in the first 64² image for `hand_visible`.
const MIN_HAND_PIXELS: usize = 12;
/// Std of the per-clip finger-pose offsets (radians).
const FINGER_NOISE: f64 = 0.06;
/// Std of the per-clip hand shape.
const BETA_STD: f64 = 0.7;

/// The seed of clip `index` of a dataset with seed `seed`.
pub fn clip_seed(seed: u64, index: u64) -> u64 {
    let mut rng = HostRng::new(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    rng.next_u64() ^ index
}

/// A clip and what the simulation knows beyond it (for tests and stats).
pub struct SimulatedClip {
    pub clip: Clip,
    /// Skinned vertices [T, 778, 3] in the first-frame camera frame.
    /// (World v2: of the labelled, noisy hand; the images show the true one.)
    pub vertices: Vec<f32>,
    /// Per frame, the first-frame-to-frame-t camera transform.
    pub cameras: Vec<Mat4>,
    pub text: String,
    /// The world that made the clip.
    pub world: World,
    /// The clip's grasp (v1: its action's).
    pub grasp: Grasp,
    /// Index of the clip's motion in `v2::motion_variants` (v1: 0).
    pub motion_variant: usize,
}

/// The per-clip draws that no input shows (betas, finger offsets, the
/// motion's amplitude, the hand's yaw and tilt, the wobble's phase). A
/// diagnostic can re-simulate a clip with them changed and everything
/// observable kept (task, scene, object instance, camera), to see what a
/// predictor that knew every observable could aim at
/// (`examples/observable_floor.rs`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum HiddenDraws {
    /// As the clip's own random stream draws them (the data).
    #[default]
    AsDrawn,
    /// At their means: betas and finger offsets 0, amplitude 1, no yaw,
    /// tilt or wobble. World v2's own choices stay as drawn (a grasp has no
    /// mean), so on v2 this is "the person's choices known".
    AtMean,
    /// Drawn again from their distributions with stream `k`; on world v2
    /// its own choices too (grasp given the object, motion variant, phase
    /// timing, label noise).
    Redrawn(u64),
}

/// The hidden per-clip draws of v1's stream, in its order: betas, finger
/// offsets, amplitude, yaw and tilt (the wobble phase follows them).
fn draw_hidden(rng: &mut HostRng) -> (Vec<f32>, Vec<f32>, f32, f32, Quat) {
    let betas: Vec<f32> = rng
        .normal_vec(NUM_BETAS, BETA_STD)
        .into_iter()
        .map(|b| b.clamp(-2.0, 2.0))
        .collect();
    let fingers = rng.normal_vec(POSE_DIM - 3, FINGER_NOISE);
    let amplitude = uniform(rng, 0.8, 1.2);
    let yaw = uniform(rng, -0.3, 0.3);
    let axis = Vec3::new(
        rng.normal() as f32,
        rng.normal() as f32,
        rng.normal() as f32,
    )
    .normalize_or(Vec3::X);
    let tilt = Quat::from_axis_angle(axis, uniform(rng, -0.12, 0.12));
    (betas, fingers, amplitude, yaw, tilt)
}

/// Builds clips; holds the MANO model, the engine, the rasterisers and the
/// frozen feature map.
pub struct WorldSimulator {
    ctx: Arc<Context>,
    model: ManoModel,
    faces: Vec<u32>,
    engine: DataEngine,
    label_raster: Rasterizer,
    image_raster: Rasterizer,
    features: ImageFeatureMap,
    tasks: Vec<Task>,
    /// Per grasp type, the anchor point in the zero-shape rest frame.
    anchors: [Vec3; 6],
    /// Root joint of the zero-shape hand, and its shape blend [3][10].
    j0: Vec3,
    j0_shapedirs: [[f32; NUM_BETAS]; 3],
    frames: usize,
    /// Which world the clips are of (`new`: v1).
    pub world: World,
    /// Diagnostic: what the hidden per-clip draws of v1's stream are
    /// (`HiddenDraws`); the data are `AsDrawn`. World v2's own draws (grasp,
    /// motion, timing, label noise) stay as drawn.
    pub hidden: HiddenDraws,
    /// Diagnostic (world v2): label the clip from the true hand instead of
    /// the noisy one (`v2::LABEL_NOISE`); the data have it `true`. Every
    /// other draw is the same either way.
    pub label_noise: bool,
    /// Render every frame with the hand and store its features
    /// (`Clip::frame_features`, what the official InterCode decoder reads in
    /// training); about eight times the image renders of a clip. Off: the
    /// clip has the first and last frames' features only.
    pub frame_features: bool,
    /// Diagnostic and tests: simulate this task instead of the drawn one
    /// (the draw is still made, so every other draw is the clip's own).
    pub task_override: Option<u32>,
}

/// The finger pose a grasp closes towards.
fn target_pose(grasp: Grasp) -> &'static [f32; 48] {
    match grasp {
        Grasp::Power | Grasp::Hook => &poses::FIST,
        Grasp::Precision | Grasp::Pinch => &poses::PINCH,
        Grasp::Flat => &poses::FIST,
        Grasp::Poke => &poses::POINT,
    }
}

/// How much of the target pose a grasp reaches at closure 1 (flat hands
/// bend only slightly; precision grips open wider than a pinch).
fn closure_gain(grasp: Grasp) -> f32 {
    match grasp {
        Grasp::Flat => 0.35,
        Grasp::Precision => 0.8,
        _ => 1.0,
    }
}

/// How far the anchor sits inside the object's surface (metres; negative:
/// off the surface, as a hook's palm behind curled fingers).
fn penetration(grasp: Grasp) -> f32 {
    match grasp {
        Grasp::Power => 0.006,
        Grasp::Hook => -0.012,
        Grasp::Flat => 0.004,
        Grasp::Precision => 0.008,
        Grasp::Pinch => 0.006,
        Grasp::Poke => 0.004,
    }
}

/// An object instance: shape, scale and pose on the table.
#[derive(Clone, Copy, Debug)]
struct ObjectInstance {
    primitive: Primitive,
    /// Half extents in the object's frame (z up after `base`).
    half: Vec3,
    /// Maps the primitive's own frame to the object frame (capsules lie down).
    base: Mat4,
    yaw: f32,
    centre: Vec3,
    color: [f32; 3],
}

impl ObjectInstance {
    fn rotation(&self) -> Mat3 {
        Mat3::from_rotation_z(self.yaw)
    }

    /// Distance from the centre to the surface along horizontal `dir` (world).
    fn reach(&self, dir: Vec3) -> f32 {
        let local = self.rotation().transpose() * dir;
        let mut best = f32::INFINITY;
        for (h, d) in [(self.half.x, local.x), (self.half.y, local.y)] {
            if d.abs() > 1e-6 {
                best = best.min(h / d.abs());
            }
        }
        match self.primitive {
            Primitive::Box { .. } => best,
            // Round in the horizontal plane.
            _ => self.half.x,
        }
    }

    fn mesh(&self, motion: &Mat4) -> crate::Result<Mesh> {
        let world = *motion
            * Mat4::from_translation(self.centre)
            * Mat4::from_rotation_z(self.yaw)
            * self.base;
        Ok(self
            .primitive
            .mesh_with_segments(OBJECT_SEGMENTS, &world)?
            .with_color(self.color))
    }
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    match i as i32 % 6 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// The colour of an object category (a fixed hue per name).
pub fn object_color(object: u32) -> [f32; 3] {
    let h = crate::data::fnv1a64(OBJECTS[object as usize].name.as_bytes());
    let hue = (h % 1000) as f32 / 1000.0;
    let sat = 0.45 + ((h >> 10) % 100) as f32 / 300.0;
    hsv(hue, sat, 0.85)
}

fn object_instance(object: u32, scale: f32, rng: &mut HostRng) -> ObjectInstance {
    let shape = OBJECTS[object as usize].shape;
    let primitive = shape.primitive(scale);
    let (half, base) = match primitive {
        Primitive::Box { size } => (Vec3::from(size) * 0.5, Mat4::IDENTITY),
        Primitive::Sphere { radius } => (Vec3::splat(radius), Mat4::IDENTITY),
        Primitive::Cylinder { radius, height } => {
            (Vec3::new(radius, radius, height * 0.5), Mat4::IDENTITY)
        }
        Primitive::Capsule { radius, length } => (
            Vec3::new(length * 0.5 + radius, radius, radius),
            Mat4::from_rotation_y(std::f32::consts::FRAC_PI_2),
        ),
        Primitive::Torus {
            major_radius,
            minor_radius,
        } => (
            Vec3::new(
                major_radius + minor_radius,
                major_radius + minor_radius,
                minor_radius,
            ),
            Mat4::IDENTITY,
        ),
    };
    let yaw = match shape {
        Shape::Cube(..) | Shape::Rod(..) => uniform(rng, -0.5, 0.5),
        _ => 0.0,
    };
    let centre = Vec3::new(uniform(rng, -0.06, 0.06), uniform(rng, -0.03, 0.06), half.z);
    ObjectInstance {
        primitive,
        half,
        base,
        yaw,
        centre,
        color: object_color(object),
    }
}

fn uniform(rng: &mut HostRng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.uniform() as f32
}

/// Axis-angle of a rotation matrix, angle in [0, π].
fn axis_angle(r: Mat3) -> Vec3 {
    let (axis, mut angle) = Quat::from_mat3(&r).normalize().to_axis_angle();
    let mut axis = axis;
    if angle > std::f32::consts::PI {
        angle = std::f32::consts::TAU - angle;
        axis = -axis;
    }
    axis * angle
}

impl WorldSimulator {
    pub fn new(ctx: &Arc<Context>, asset: &ManoAsset, frames: usize) -> anyhow::Result<Self> {
        if frames == 0 {
            anyhow::bail!("synthetic world: clips need at least one frame");
        }
        let model = asset.model(ctx)?;
        let mut j0_shapedirs = [[0.0; NUM_BETAS]; 3];
        for (c, row) in j0_shapedirs.iter_mut().enumerate() {
            row.copy_from_slice(&model.j_shapedirs[c * NUM_BETAS..(c + 1) * NUM_BETAS]);
        }
        let j0 = Vec3::from_slice(&model.j_template[..3]);
        let mut sim = WorldSimulator {
            ctx: ctx.clone(),
            faces: asset.faces.iter().flatten().copied().collect(),
            engine: DataEngine::new(ctx, asset)?,
            label_raster: Rasterizer::new(ctx)?,
            image_raster: Rasterizer::new(ctx)?,
            features: ImageFeatureMap::new(),
            tasks: taxonomy::tasks(),
            anchors: [Vec3::ZERO; 6],
            j0,
            j0_shapedirs,
            model,
            frames,
            world: World::V1,
            hidden: HiddenDraws::AsDrawn,
            label_noise: true,
            task_override: None,
            frame_features: false,
        };
        sim.anchors = sim.grasp_anchors()?;
        Ok(sim)
    }

    /// A simulator of `world`.
    pub fn with_world(
        ctx: &Arc<Context>,
        asset: &ManoAsset,
        frames: usize,
        world: World,
    ) -> anyhow::Result<Self> {
        let mut sim = WorldSimulator::new(ctx, asset, frames)?;
        sim.world = world;
        Ok(sim)
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The anchor of each grasp on the zero-shape hand closed to its
    /// typical contact closure: the palm centre (power, hook, flat), the
    /// midpoint of the thumb and index tips (precision, pinch), the index
    /// tip (poke).
    fn grasp_anchors(&self) -> anyhow::Result<[Vec3; 6]> {
        let n = Grasp::ALL.len();
        let mut pose = vec![0.0f32; n * POSE_DIM];
        for (g, grasp) in Grasp::ALL.iter().enumerate() {
            let target = target_pose(*grasp);
            let c = 0.75 * closure_gain(*grasp);
            for k in 3..POSE_DIM {
                pose[g * POSE_DIM + k] = target[k] * c;
            }
        }
        let verts = self.skin(&pose, &vec![0.0; n * NUM_BETAS], &vec![0.0; n * 3])?;
        let v = |g: usize, i: usize| Vec3::from_slice(&verts[(g * NUM_VERTS + i) * 3..][..3]);
        let [thumb, index, ..] = crate::ops::lbs::MANO_FINGERTIPS.map(|i| i as usize);
        let mut out = [Vec3::ZERO; 6];
        for (g, grasp) in Grasp::ALL.iter().enumerate() {
            out[g] = match grasp {
                Grasp::Power | Grasp::Hook | Grasp::Flat => {
                    // Palmar surface between wrist and knuckles.
                    let palm: Vec<Vec3> = (0..NUM_VERTS)
                        .map(|i| v(g, i))
                        .filter(|p| p.x > 0.02 && p.x < 0.075 && p.z.abs() < 0.03)
                        .collect();
                    let min_y = palm.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
                    let mean = palm.iter().copied().sum::<Vec3>() / palm.len().max(1) as f32;
                    Vec3::new(mean.x, min_y, mean.z)
                }
                Grasp::Precision | Grasp::Pinch => (v(g, thumb) + v(g, index)) * 0.5,
                Grasp::Poke => v(g, index),
            };
        }
        Ok(out)
    }

    fn skin(&self, pose: &[f32], betas: &[f32], trans: &[f32]) -> anyhow::Result<Vec<f32>> {
        let b = pose.len() / POSE_DIM;
        let out = self.model.forward(
            &Tensor::from_slice(&self.ctx, pose, &[b, POSE_DIM])?,
            &Tensor::from_slice(&self.ctx, betas, &[b, NUM_BETAS])?,
            &Tensor::from_slice(&self.ctx, trans, &[b, 3])?,
        )?;
        Ok(out.vertices.to_vec()?)
    }

    fn root_joint(&self, betas: &[f32]) -> Vec3 {
        let mut j = self.j0;
        for c in 0..3 {
            j[c] += self.j0_shapedirs[c]
                .iter()
                .zip(betas)
                .map(|(d, b)| d * b)
                .sum::<f32>();
        }
        j
    }

    /// Renders one colour image from `camera` of the table, the object and
    /// optionally the hand (world-space vertices); also returns the hand's
    /// pixel count.
    fn render_image(
        &self,
        scene: &SceneSpec,
        camera: &Camera,
        object: &Mesh,
        hand: Option<&Mesh>,
    ) -> anyhow::Result<(Image, usize)> {
        let table = Primitive::Box { size: TABLE_SIZE }
            .mesh(&Mat4::from_translation(Vec3::new(
                0.0,
                0.1,
                -TABLE_SIZE[2] * 0.5,
            )))?
            .with_color(scene.table_color);
        let mut meshes = vec![&table, object];
        if let Some(h) = hand {
            meshes.push(h);
        }
        let options = RenderOptions {
            shaded: true,
            background: scene.background,
            ambient: scene.ambient,
            diffuse: scene.diffuse,
        };
        let frame = self.image_raster.render(camera, &meshes, &options)?;
        let hand_pixels = if hand.is_some() {
            frame.mask_area(3)
        } else {
            0
        };
        Ok((frame.rgb_image().expect("shaded render"), hand_pixels))
    }

    /// Simulates clip `index` of a dataset with seed `seed`.
    pub fn simulate(&self, seed: u64, index: u64) -> anyhow::Result<SimulatedClip> {
        let t_len = self.frames;
        let mut rng = HostRng::new(clip_seed(seed, index));
        let mut task_id = (rng.next_u64() % self.tasks.len() as u64) as u32;
        if let Some(t) = self.task_override {
            if t as usize >= self.tasks.len() {
                anyhow::bail!(
                    "task override {t}: the synthetic world has {} tasks",
                    self.tasks.len()
                );
            }
            task_id = t;
        }
        let task = self.tasks[task_id as usize];
        let action = &ACTIONS[task.action as usize];
        let scene_id = (rng.next_u64() % SCENE_SPECS.len() as u64) as u32;
        let scene = &SCENE_SPECS[scene_id as usize];
        let scale = uniform(&mut rng, SIZE_RANGE.0, SIZE_RANGE.1);
        let object = object_instance(task.object, scale, &mut rng);
        let (betas, finger_noise, amplitude, yaw, tilt) = draw_hidden(&mut rng);
        let wobble_phase = uniform(&mut rng, 0.0, std::f32::consts::TAU);
        let eye_jitter = Vec3::new(
            uniform(&mut rng, -1.0, 1.0),
            uniform(&mut rng, -1.0, 1.0),
            uniform(&mut rng, -1.0, 1.0),
        ) * scene.eye_jitter;
        let drift = Vec3::new(
            rng.normal() as f32,
            rng.normal() as f32,
            0.5 * rng.normal() as f32,
        )
        .normalize_or(Vec3::X)
            * (scene.drift * rng.uniform() as f32);
        let engine_seed = rng.next_u64();
        // Drawn above either way, so the random stream (and every observable
        // draw) is the same clip's.
        let (betas, finger_noise, amplitude, yaw, tilt, wobble_gain) = match self.hidden {
            HiddenDraws::AsDrawn => (betas, finger_noise, amplitude, yaw, tilt, 1.0),
            HiddenDraws::AtMean => (
                vec![0.0; betas.len()],
                vec![0.0; finger_noise.len()],
                1.0,
                0.0,
                Quat::IDENTITY,
                0.0,
            ),
            HiddenDraws::Redrawn(k) => {
                let mut r =
                    HostRng::new(clip_seed(seed, index) ^ k.wrapping_mul(0xA24B_AED4_963E_E407));
                let (betas, fingers, amplitude, yaw, tilt) = draw_hidden(&mut r);
                (betas, fingers, amplitude, yaw, tilt, 1.0)
            }
        };
        let wobble_phase = match self.hidden {
            HiddenDraws::Redrawn(k) => {
                uniform(&mut HostRng::new(k ^ index), 0.0, std::f32::consts::TAU)
            }
            _ => wobble_phase,
        };

        // World v2's own draws (grasp, motion, phases; then label noise).
        let choices = match self.world {
            World::V1 => None,
            World::V2 => Some(v2::choices(
                match self.hidden {
                    HiddenDraws::Redrawn(k) => {
                        clip_seed(seed, index) ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    }
                    _ => clip_seed(seed, index),
                },
                task.action,
                task.object,
                object.half.to_array(),
            )),
        };
        let motion_kind = choices.as_ref().map_or(action.motion, |c| c.motion);

        // The grasp: palm normal n (towards the object), finger direction f.
        let grasp = choices.as_ref().map_or(action.grasp, |c| c.grasp);
        let heading = Mat3::from_rotation_z(yaw);
        let forward = heading * Vec3::Y;
        let (n, contact) = if grasp.from_side() {
            let n = heading * Vec3::NEG_X;
            let height = (object.half.z * 1.1)
                .min(0.10)
                .max(object.half.z * 0.5)
                .min(2.0 * object.half.z);
            let centre = Vec3::new(object.centre.x, object.centre.y, height);
            (n, centre - n * object.reach(-n))
        } else {
            (Vec3::NEG_Z, object.centre + Vec3::Z * object.half.z)
        };
        // MANO axes: fingers −x, palm −y, thumb +z.
        let hand_rot0 = Mat3::from_quat(tilt) * Mat3::from_cols(-forward, -n, forward.cross(n));
        let anchor = self.anchors[grasp.index()];
        let anchor_world = contact + n * penetration(grasp);
        let wrist0 = anchor_world - hand_rot0 * (anchor - self.j0);
        let pivot = match motion::pivot_of(motion_kind) {
            Pivot::ObjectAxis => Vec3::new(object.centre.x, object.centre.y, contact.z),
            Pivot::GraspPoint => contact,
        };
        let withdraw_dir = -n * 0.07 + Vec3::Z * 0.07 - forward * 0.03;

        // Per frame: hand and object in the world, and the camera.
        let eye0 = object.centre + scene.eye_offset + eye_jitter;
        let look0 = object.centre + Vec3::new(0.03, 0.0, 0.03);
        let label_k = Intrinsics::centred(scene.focal * LABEL_SIZE as f32, LABEL_SIZE, LABEL_SIZE);
        let image_k = Intrinsics::centred(scene.focal * IMAGE_SIZE as f32, IMAGE_SIZE, IMAGE_SIZE);
        let mut hand_rot = Vec::with_capacity(t_len);
        let mut wrist = Vec::with_capacity(t_len);
        let mut closure = Vec::with_capacity(t_len);
        let mut object_motion = Vec::with_capacity(t_len);
        let mut world_to_cam = Vec::with_capacity(t_len);
        for t in 0..t_len {
            let s = if t_len > 1 {
                t as f32 / (t_len - 1) as f32
            } else {
                0.0
            };
            let m = match &choices {
                None => motion::sample(action, s, amplitude),
                Some(c) => motion::sample_phased(c.motion, action.closure, s, amplitude, &c.timing),
            };
            let r = Mat3::from_quat(m.rotation);
            let wobble = Vec3::new(
                (9.0 * s + wobble_phase).sin(),
                (7.0 * s + 2.0 * wobble_phase).sin(),
                (11.0 * s + wobble_phase).cos() - wobble_phase.cos(),
            ) * 0.002
                * s
                * wobble_gain;
            let w = pivot + m.displacement + r * (wrist0 - pivot) + withdraw_dir * m.withdraw;
            hand_rot.push(r * hand_rot0);
            wrist.push(w + wobble);
            closure.push(m.closure);
            object_motion.push(if action.carries_object {
                Mat4::from_translation(pivot + m.displacement)
                    * Mat4::from_mat3(r)
                    * Mat4::from_translation(-pivot)
            } else {
                Mat4::IDENTITY
            });
            let look = look0.lerp(w, 0.3 * s);
            let eye = eye0 + drift * s;
            world_to_cam.push(Camera::look_at(label_k, eye, look, Vec3::Z)?.world_to_camera);
        }
        let cam0 = world_to_cam[0];
        let cam0_inv = cam0.inverse();
        let r_c0 = Mat3::from_mat4(cam0);
        // Frame 0 is the reference exactly (not up to rounding).
        let cameras: Vec<Mat4> = world_to_cam
            .iter()
            .enumerate()
            .map(|(t, w)| {
                if t == 0 {
                    Mat4::IDENTITY
                } else {
                    *w * cam0_inv
                }
            })
            .collect();

        // MANO parameters in the first-frame camera frame.
        let j0 = self.root_joint(&betas);
        let gain = closure_gain(grasp);
        let target = target_pose(grasp);
        let mut pose = vec![0.0f32; t_len * POSE_DIM];
        let mut trans = vec![0.0f32; t_len * 3];
        for t in 0..t_len {
            let row = &mut pose[t * POSE_DIM..(t + 1) * POSE_DIM];
            row[..3].copy_from_slice(&axis_angle(r_c0 * hand_rot[t]).to_array());
            for k in 3..POSE_DIM {
                row[k] = target[k] * closure[t] * gain + finger_noise[k - 3];
            }
            let w_c = cam0.transform_point3(wrist[t]);
            trans[t * 3..t * 3 + 3].copy_from_slice(&(w_c - j0).to_array());
        }
        let betas_t: Vec<f32> = (0..t_len).flat_map(|_| betas.iter().copied()).collect();
        // The true hand (the images show it); v2 labels a noisy copy.
        let true_vertices = self.skin(&pose, &betas_t, &trans)?;
        let vertices = match &choices {
            Some(c) if self.label_noise => {
                let mut noise_rng = c.rng.clone();
                let n = v2::LABEL_NOISE;
                let fingers = n.unit_noise(&mut noise_rng, t_len, POSE_DIM - 3);
                let wrist = n.unit_noise(&mut noise_rng, t_len, 3);
                for t in 0..t_len {
                    for k in 3..POSE_DIM {
                        pose[t * POSE_DIM + k] +=
                            n.finger_std * fingers[t * (POSE_DIM - 3) + k - 3];
                    }
                    for k in 0..3 {
                        trans[t * 3 + k] += n.trans_std[k] * wrist[t * 3 + k];
                    }
                }
                self.skin(&pose, &betas_t, &trans)?
            }
            _ => true_vertices.clone(),
        };

        // Object masks from each frame's camera; hand vertices in that camera.
        let per_frame = NUM_VERTS * 3;
        let mut masks = Vec::with_capacity(t_len * (LABEL_SIZE * LABEL_SIZE) as usize);
        let mut depths = Vec::with_capacity(masks.capacity());
        let mut verts_t = Vec::with_capacity(vertices.len());
        let mut object_meshes = Vec::with_capacity(t_len);
        for t in 0..t_len {
            let mesh = object.mesh(&object_motion[t])?;
            let camera = Camera::new(label_k, world_to_cam[t])?;
            let frame = self
                .label_raster
                .render(&camera, &[&mesh], &RenderOptions::labels())?;
            masks.extend(frame.ids.iter().map(|&i| (i == 1) as u8));
            depths.extend_from_slice(&frame.depth);
            for p in vertices[t * per_frame..(t + 1) * per_frame].chunks(3) {
                let q = cameras[t].transform_point3(Vec3::from_slice(p));
                verts_t.extend_from_slice(&q.to_array());
            }
            object_meshes.push(mesh);
        }
        let config = EngineConfig {
            seed: engine_seed,
            ..EngineConfig::default()
        };
        let labels = self.engine.contacts_of_vertices_occluded(
            &verts_t,
            label_k,
            &masks,
            Some(&depths),
            &config,
        )?;
        let mut contact_points = vec![0.0f32; t_len * 3];
        for t in 0..t_len {
            let mut sum = Vec3::ZERO;
            let mut count = 0usize;
            for v in 0..NUM_VERTS {
                if labels.contacts[t * NUM_VERTS + v] != 0 {
                    sum += Vec3::from_slice(&vertices[(t * NUM_VERTS + v) * 3..][..3]);
                    count += 1;
                }
            }
            if count > 0 {
                contact_points[t * 3..t * 3 + 3].copy_from_slice(&(sum / count as f32).to_array());
            }
        }

        // Images: first and last frame, with and without the hand; with
        // `frame_features`, every frame with the hand.
        let hand_image = |t: usize| -> anyhow::Result<(Vec<f32>, usize)> {
            let camera = Camera::new(image_k, world_to_cam[t])?;
            let hand_world: Vec<f32> = true_vertices[t * per_frame..(t + 1) * per_frame]
                .chunks(3)
                .flat_map(|p| cam0_inv.transform_point3(Vec3::from_slice(p)).to_array())
                .collect();
            let hand = Mesh::from_flat(&hand_world, &self.faces)?.with_color(HAND_COLOR);
            let (with, pixels) =
                self.render_image(scene, &camera, &object_meshes[t], Some(&hand))?;
            Ok((self.features.features(&with)?, pixels))
        };
        let mut feats = Vec::with_capacity(4);
        let mut first_hand_pixels = 0;
        let mut hand_feats: Vec<Option<Vec<f32>>> = vec![None; t_len];
        for (k, t) in [0, t_len - 1].into_iter().enumerate() {
            let camera = Camera::new(image_k, world_to_cam[t])?;
            let (with, pixels) = hand_image(t)?;
            let (without, _) = self.render_image(scene, &camera, &object_meshes[t], None)?;
            if k == 0 {
                first_hand_pixels = pixels;
            }
            hand_feats[t] = Some(with.clone());
            feats.push(with);
            feats.push(self.features.features(&without)?);
        }
        let mut frame_features = Vec::new();
        if self.frame_features {
            frame_features.reserve(t_len * crate::synth::features::IMAGE_DIM);
            for (t, done) in hand_feats.into_iter().enumerate() {
                let f = match done {
                    Some(f) => f,
                    None => hand_image(t)?.0,
                };
                frame_features.extend_from_slice(&f);
            }
        }
        let text = taxonomy::task_text(task.action, task.object);

        let mut trajectory = vec![0.0f32; t_len * crate::model::trajectory::DIM];
        for t in 0..t_len {
            let row = &mut trajectory[t * crate::model::trajectory::DIM..]
                [..crate::model::trajectory::DIM];
            row[crate::model::trajectory::POSE]
                .copy_from_slice(&pose[t * POSE_DIM..(t + 1) * POSE_DIM]);
            row[crate::model::trajectory::BETAS].copy_from_slice(&betas);
            row[crate::model::trajectory::HAND_TRANS].copy_from_slice(&trans[t * 3..t * 3 + 3]);
            let r = Mat3::from_mat4(cameras[t]);
            let (r0, r1) = (r.row(0), r.row(1));
            row[crate::model::trajectory::CAMERA_ROT6D]
                .copy_from_slice(&[r0.x, r0.y, r0.z, r1.x, r1.y, r1.z]);
            row[crate::model::trajectory::CAMERA_TRANS]
                .copy_from_slice(&cameras[t].w_axis.truncate().to_array());
        }
        let [image, image_nohand, goal, goal_nohand]: [Vec<f32>; 4] =
            feats.try_into().expect("four renders");
        let clip = Clip {
            trajectory,
            contacts: labels.contacts,
            contact_points,
            image_features: image,
            image_features_nohand: image_nohand,
            goal_features: goal,
            goal_features_nohand: goal_nohand,
            text_features: text_features(&text)?,
            labels: ClipLabels {
                action: task.action,
                object: task.object,
                task: task_id,
                scene: scene_id,
            },
            hand_visible: first_hand_pixels >= MIN_HAND_PIXELS,
            frame_features,
        };
        Ok(SimulatedClip {
            clip,
            vertices,
            cameras,
            text,
            world: self.world,
            grasp,
            motion_variant: choices.as_ref().map_or(0, |c| c.motion_variant),
        })
    }
}
