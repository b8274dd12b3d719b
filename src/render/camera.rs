//! Pinhole cameras in the OpenCV convention (x right, y down, z forward, as
//! the HoloAssist and ARCTIC cameras), and their projection to wgpu clip space.
//!
//! Pixel convention (OpenCV's): a camera-frame point (x, y, z) projects to
//! u = fx·x/z + cx, v = fy·y/z + cy, where integer (u, v) is the *centre* of
//! pixel (column u, row v); pixel (i, j) covers [i − ½, i + ½) × [j − ½, j + ½).
//! So the principal point of a centred W×H camera is ((W−1)/2, (H−1)/2).
//! wgpu's framebuffer puts pixel centres at i + ½, which `clip_from_camera`
//! accounts for.

use glam::{Mat3, Mat4, Vec3, Vec4};

use crate::runtime::{shape_err, Result};

/// Pinhole intrinsics in pixels, and the image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// A camera with square pixels, focal length `f` and the principal point
    /// at the image centre.
    pub fn centred(f: f32, width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            fx: f,
            fy: f,
            cx: (width as f32 - 1.0) / 2.0,
            cy: (height as f32 - 1.0) / 2.0,
            width,
            height,
        }
    }

    /// The 3×3 matrix K (row-major rows [fx 0 cx], [0 fy cy], [0 0 1]).
    pub fn matrix(&self) -> [[f32; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// A camera: intrinsics, a world-to-camera rigid transform and the depth
/// range kept by the rasteriser (metres along +z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    /// p_cam = world_to_camera · [p_world; 1]; rotation + translation only.
    pub world_to_camera: Mat4,
    pub near: f32,
    pub far: f32,
}

impl Camera {
    pub const DEFAULT_NEAR: f32 = 0.01;
    pub const DEFAULT_FAR: f32 = 100.0;

    /// A camera with extrinsics `world_to_camera`. Errors when the image is
    /// empty, a focal length is not positive and finite, or the transform is
    /// not rigid (orthonormal rotation with determinant +1, last row 0 0 0 1).
    pub fn new(intrinsics: Intrinsics, world_to_camera: Mat4) -> Result<Camera> {
        let op = "Camera::new";
        let k = intrinsics;
        if k.width == 0 || k.height == 0 {
            return Err(shape_err(
                op,
                format!("image size {}x{} is empty", k.width, k.height),
            ));
        }
        let finite = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite());
        if !finite || k.fx <= 0.0 || k.fy <= 0.0 {
            return Err(shape_err(
                op,
                format!(
                    "intrinsics fx {} fy {} cx {} cy {}: focal lengths must be positive and all finite",
                    k.fx, k.fy, k.cx, k.cy
                ),
            ));
        }
        let r = Mat3::from_mat4(world_to_camera);
        let orthonormal = (r * r.transpose()).abs_diff_eq(Mat3::IDENTITY, 1e-4);
        let last_row = world_to_camera.row(3);
        if !orthonormal
            || (r.determinant() - 1.0).abs() > 1e-4
            || !last_row.abs_diff_eq(Vec4::W, 1e-6)
            || !world_to_camera.is_finite()
        {
            return Err(shape_err(
                op,
                format!("world_to_camera is not a rigid transform: {world_to_camera:?}"),
            ));
        }
        Ok(Camera {
            intrinsics,
            world_to_camera,
            near: Self::DEFAULT_NEAR,
            far: Self::DEFAULT_FAR,
        })
    }

    /// A camera at `eye` looking at `target`; `up` is the world direction that
    /// appears upwards in the image (the camera's −y).
    pub fn look_at(intrinsics: Intrinsics, eye: Vec3, target: Vec3, up: Vec3) -> Result<Camera> {
        let z = (target - eye).normalize_or_zero();
        let x = z.cross(up).normalize_or_zero();
        if z == Vec3::ZERO || x == Vec3::ZERO {
            return Err(shape_err(
                "Camera::look_at",
                format!("eye {eye} equals target {target}, or up {up} is parallel to the view direction"),
            ));
        }
        let y = z.cross(x);
        let rotation = Mat3::from_cols(x, y, z).transpose();
        let t = -(rotation * eye);
        let world_to_camera = Mat4::from_cols(
            rotation.x_axis.extend(0.0),
            rotation.y_axis.extend(0.0),
            rotation.z_axis.extend(0.0),
            t.extend(1.0),
        );
        Camera::new(intrinsics, world_to_camera)
    }

    /// Sets the kept depth range [near, far] (metres, 0 < near < far).
    pub fn with_depth_range(mut self, near: f32, far: f32) -> Result<Camera> {
        if !(near > 0.0 && far > near && far.is_finite()) {
            return Err(shape_err(
                "Camera::with_depth_range",
                format!("need 0 < near < far < inf, got near {near} far {far}"),
            ));
        }
        self.near = near;
        self.far = far;
        Ok(self)
    }

    pub fn width(&self) -> u32 {
        self.intrinsics.width
    }

    pub fn height(&self) -> u32 {
        self.intrinsics.height
    }

    /// The camera centre in world coordinates.
    pub fn position(&self) -> Vec3 {
        self.world_to_camera.inverse().w_axis.truncate()
    }

    /// World point → camera frame.
    pub fn to_camera(&self, p_world: Vec3) -> Vec3 {
        self.world_to_camera.transform_point3(p_world)
    }

    /// World point → (u, v, z): pixel coordinates (OpenCV convention, see the
    /// module doc) and the camera-frame depth. None when z is not positive.
    pub fn project(&self, p_world: Vec3) -> Option<[f32; 3]> {
        let p = self.to_camera(p_world);
        if p.z <= 0.0 {
            return None;
        }
        let k = &self.intrinsics;
        Some([k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z])
    }

    /// The pixel (column, row) containing the pixel coordinates (u, v), or
    /// None outside the image.
    pub fn pixel_of(&self, u: f32, v: f32) -> Option<(u32, u32)> {
        let (i, j) = ((u + 0.5).floor(), (v + 0.5).floor());
        let inside = i >= 0.0
            && j >= 0.0
            && i < self.intrinsics.width as f32
            && j < self.intrinsics.height as f32;
        inside.then_some((i as u32, j as u32))
    }

    /// Camera frame → wgpu clip space. NDC x = 2(u + ½)/W − 1 and
    /// y = 1 − 2(v + ½)/H (wgpu's NDC y points up, image rows go down);
    /// depth z_ndc = far(z − near) / (z(far − near)) ∈ [0, 1] with w = z.
    pub fn clip_from_camera(&self) -> Mat4 {
        let k = &self.intrinsics;
        let (w, h) = (k.width as f32, k.height as f32);
        let (n, f) = (self.near, self.far);
        Mat4::from_cols(
            Vec4::new(2.0 * k.fx / w, 0.0, 0.0, 0.0),
            Vec4::new(0.0, -2.0 * k.fy / h, 0.0, 0.0),
            Vec4::new(
                2.0 * (k.cx + 0.5) / w - 1.0,
                1.0 - 2.0 * (k.cy + 0.5) / h,
                f / (f - n),
                1.0,
            ),
            Vec4::new(0.0, 0.0, -f * n / (f - n), 0.0),
        )
    }

    /// World → wgpu clip space.
    pub fn clip_from_world(&self) -> Mat4 {
        self.clip_from_camera() * self.world_to_camera
    }
}
