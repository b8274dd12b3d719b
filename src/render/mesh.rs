//! Triangle meshes (positions, faces, optional per-vertex colours) and the
//! object primitives of the synthetic world as meshes.
//!
//! Faces wind counter-clockwise seen from outside, so (b − a) × (c − a)
//! points outwards. Primitives are built in their own frame, centred on the
//! origin; a transform places them in the world.

use std::f32::consts::{PI, TAU};

use glam::{Mat4, Vec3};

use crate::runtime::{shape_err, Result};

/// The colour of meshes built without one (a neutral light grey).
pub const DEFAULT_COLOR: [f32; 3] = [0.8, 0.8, 0.8];

#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub faces: Vec<[u32; 3]>,
    /// Linear RGB in [0, 1] per vertex; None draws `DEFAULT_COLOR`.
    pub colors: Option<Vec<[f32; 3]>>,
}

impl Mesh {
    /// A mesh; errors when a face names a vertex that does not exist or a
    /// position is not finite.
    pub fn new(positions: Vec<[f32; 3]>, faces: Vec<[u32; 3]>) -> Result<Mesh> {
        let n = positions.len();
        if let Some((f, face)) = faces
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|&i| i as usize >= n))
        {
            return Err(shape_err(
                "Mesh::new",
                format!("face {f} = {face:?} indexes past the {n} vertices"),
            ));
        }
        if let Some(v) = positions
            .iter()
            .position(|p| p.iter().any(|c| !c.is_finite()))
        {
            return Err(shape_err(
                "Mesh::new",
                format!("vertex {v} = {:?} is not finite", positions[v]),
            ));
        }
        Ok(Mesh {
            positions,
            faces,
            colors: None,
        })
    }

    /// A mesh from flat arrays: `vertices` [V, 3] and `faces` [F, 3], as they
    /// come out of tensors.
    pub fn from_flat(vertices: &[f32], faces: &[u32]) -> Result<Mesh> {
        if !vertices.len().is_multiple_of(3) || !faces.len().is_multiple_of(3) {
            return Err(shape_err(
                "Mesh::from_flat",
                format!(
                    "vertices ({} values) and faces ({} values) must both be [N, 3]",
                    vertices.len(),
                    faces.len()
                ),
            ));
        }
        let positions = vertices.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let faces = faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        Mesh::new(positions, faces)
    }

    /// Sets per-vertex colours; errors on a count that differs from the
    /// vertex count.
    pub fn with_colors(mut self, colors: Vec<[f32; 3]>) -> Result<Mesh> {
        if colors.len() != self.positions.len() {
            return Err(shape_err(
                "Mesh::with_colors",
                format!(
                    "{} colours for {} vertices",
                    colors.len(),
                    self.positions.len()
                ),
            ));
        }
        self.colors = Some(colors);
        Ok(self)
    }

    /// Gives every vertex the same colour.
    pub fn with_color(mut self, rgb: [f32; 3]) -> Mesh {
        self.colors = Some(vec![rgb; self.positions.len()]);
        self
    }

    /// The mesh with every position mapped by `transform` (an affine map).
    pub fn transformed(&self, transform: &Mat4) -> Mesh {
        let positions = self
            .positions
            .iter()
            .map(|&p| transform.transform_point3(Vec3::from(p)).to_array())
            .collect();
        Mesh {
            positions,
            faces: self.faces.clone(),
            colors: self.colors.clone(),
        }
    }

    /// The mean of the vertex positions (zero for an empty mesh).
    pub fn centroid(&self) -> Vec3 {
        if self.positions.is_empty() {
            return Vec3::ZERO;
        }
        let sum: Vec3 = self.positions.iter().map(|&p| Vec3::from(p)).sum();
        sum / self.positions.len() as f32
    }

    /// Area-weighted vertex normals (unit length; zero for a vertex in no
    /// face or only in degenerate ones).
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let mut normals = vec![Vec3::ZERO; self.positions.len()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| Vec3::from(self.positions[i as usize]));
            let n = (b - a).cross(c - a); // length = twice the area
            for &i in f {
                normals[i as usize] += n;
            }
        }
        normals
            .into_iter()
            .map(|n| n.normalize_or_zero().to_array())
            .collect()
    }

    /// The signed volume enclosed (positive for a closed mesh with outward
    /// winding).
    pub fn signed_volume(&self) -> f32 {
        let mut v = 0.0f64;
        for f in &self.faces {
            let [a, b, c] = f.map(|i| Vec3::from(self.positions[i as usize]).as_dvec3());
            v += a.dot(b.cross(c)) / 6.0;
        }
        v as f32
    }
}

/// An object shape of the synthetic world. Sizes are full extents in metres;
/// axial shapes run along their local z axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    /// A cuboid with edge lengths (x, y, z).
    Box {
        size: [f32; 3],
    },
    Sphere {
        radius: f32,
    },
    /// A capped cylinder of `height` along z.
    Cylinder {
        radius: f32,
        height: f32,
    },
    /// A cylinder of `length` along z with hemispherical ends (total length
    /// `length + 2·radius`).
    Capsule {
        radius: f32,
        length: f32,
    },
    /// A ring in the xy plane (a handle): the tube's centre line has radius
    /// `major_radius`, the tube radius `minor_radius`.
    Torus {
        major_radius: f32,
        minor_radius: f32,
    },
}

impl Primitive {
    /// Segments around the axis (and rings along it) of curved shapes.
    pub const SEGMENTS: u32 = 32;

    /// The shape as a mesh, placed in the world by `transform`.
    pub fn mesh(&self, transform: &Mat4) -> Result<Mesh> {
        self.mesh_with_segments(Self::SEGMENTS, transform)
    }

    /// As `mesh`, with `segments` (≥ 3) around each circle.
    pub fn mesh_with_segments(&self, segments: u32, transform: &Mat4) -> Result<Mesh> {
        let sizes: Vec<f32> = match *self {
            Primitive::Box { size } => size.to_vec(),
            Primitive::Sphere { radius } => vec![radius],
            Primitive::Cylinder { radius, height } => vec![radius, height],
            Primitive::Capsule { radius, length } => vec![radius, length],
            Primitive::Torus {
                major_radius,
                minor_radius,
            } => vec![major_radius, minor_radius],
        };
        // Only a capsule's length (its second size) may be zero: a sphere.
        let may_be_zero = |i: usize| matches!(self, Primitive::Capsule { .. }) && i == 1;
        let bad_size = sizes
            .iter()
            .enumerate()
            .any(|(i, &s)| !s.is_finite() || s < 0.0 || (s == 0.0 && !may_be_zero(i)));
        let bad_torus = matches!(self, Primitive::Torus { major_radius, minor_radius } if minor_radius >= major_radius);
        if bad_size || bad_torus || segments < 3 {
            return Err(shape_err(
                "Primitive::mesh",
                format!("{self:?} with {segments} segments: sizes must be positive (a capsule's length may be 0, a torus' tube thinner than its ring) and segments >= 3"),
            ));
        }
        let local = match *self {
            Primitive::Box { size } => cuboid(size),
            Primitive::Sphere { radius } => sphere(radius, segments),
            Primitive::Cylinder { radius, height } => cylinder(radius, height, segments),
            Primitive::Capsule { radius, length } => capsule(radius, length, segments),
            Primitive::Torus {
                major_radius,
                minor_radius,
            } => torus(major_radius, minor_radius, segments),
        };
        Ok(local.transformed(transform))
    }
}

fn mesh_unchecked(positions: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Mesh {
    Mesh {
        positions: positions.into_iter().map(|p| p.to_array()).collect(),
        faces,
        colors: None,
    }
}

/// Four vertices per side so that each side shades flat.
fn cuboid(size: [f32; 3]) -> Mesh {
    let h = Vec3::from(size) / 2.0;
    let mut positions = Vec::with_capacity(24);
    let mut faces = Vec::with_capacity(12);
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut n = Vec3::ZERO;
            n[axis] = sign;
            // (u, v, n) right-handed, so u × v = n and the quad winds outwards.
            let mut u = Vec3::ZERO;
            u[(axis + 1) % 3] = 1.0;
            let v = n.cross(u);
            let base = positions.len() as u32;
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                positions.push((n + u * su + v * sv) * h);
            }
            faces.push([base, base + 1, base + 2]);
            faces.push([base, base + 2, base + 3]);
        }
    }
    mesh_unchecked(positions, faces)
}

/// A surface of revolution about z: `profile` gives (radius, z) from the
/// bottom pole upwards. Points with radius 0 become single pole vertices.
fn revolve(profile: &[(f32, f32)], segments: u32) -> Mesh {
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    // Index of each profile point's first vertex; poles have one vertex.
    let mut rows = Vec::with_capacity(profile.len());
    for &(r, z) in profile {
        rows.push((positions.len() as u32, r == 0.0));
        if r == 0.0 {
            positions.push(Vec3::new(0.0, 0.0, z));
        } else {
            for s in 0..segments {
                let a = TAU * s as f32 / segments as f32;
                positions.push(Vec3::new(r * a.cos(), r * a.sin(), z));
            }
        }
    }
    let at = |(start, pole): (u32, bool), s: u32| if pole { start } else { start + s % segments };
    for w in rows.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        for s in 0..segments {
            let (a, b) = (at(lo, s), at(lo, s + 1));
            let (c, d) = (at(hi, s + 1), at(hi, s));
            // Going up the profile and counter-clockwise around z: outward.
            if !lo.1 {
                faces.push([a, b, c]);
            }
            if !hi.1 {
                faces.push([a, c, d]);
            }
        }
    }
    mesh_unchecked(positions, faces)
}

fn sphere(radius: f32, segments: u32) -> Mesh {
    let rings = (segments / 2).max(2);
    let profile: Vec<(f32, f32)> = (0..=rings)
        .map(|i| {
            let polar = PI * (1.0 - i as f32 / rings as f32); // from the bottom pole
            let r = if i == 0 || i == rings {
                0.0
            } else {
                radius * polar.sin()
            };
            (r, radius * polar.cos())
        })
        .collect();
    revolve(&profile, segments)
}

/// Rim vertices are doubled (one ring for the side, one per cap) so caps
/// shade flat.
fn cylinder(radius: f32, height: f32, segments: u32) -> Mesh {
    let h = height / 2.0;
    let profile = [
        (0.0, -h),
        (radius, -h),
        (radius, -h),
        (radius, h),
        (radius, h),
        (0.0, h),
    ];
    let mut mesh = revolve(&profile, segments);
    // Drop the zero-area faces between the doubled rims.
    let p = mesh.positions.clone();
    mesh.faces.retain(|f| {
        let [a, b, c] = f.map(|i| Vec3::from(p[i as usize]));
        (b - a).cross(c - a).length_squared() > 0.0
    });
    mesh
}

fn capsule(radius: f32, length: f32, segments: u32) -> Mesh {
    let quarter = (segments / 4).max(2);
    let h = length / 2.0;
    let mut profile = Vec::new();
    for i in 0..=quarter {
        let a = (PI / 2.0) * (i as f32 / quarter as f32); // 0 at the bottom pole
        profile.push((radius * a.sin(), -h - radius * a.cos()));
    }
    for i in 0..=quarter {
        let a = (PI / 2.0) * (i as f32 / quarter as f32);
        profile.push((radius * a.cos(), h + radius * a.sin()));
    }
    profile[0].0 = 0.0;
    let last = profile.len() - 1;
    profile[last].0 = 0.0;
    if length == 0.0 {
        profile.remove(quarter as usize + 1); // the equator ring would be doubled
    }
    revolve(&profile, segments)
}

fn torus(major: f32, minor: f32, segments: u32) -> Mesh {
    let tube = (segments / 2).max(3);
    let mut positions = Vec::with_capacity((segments * tube) as usize);
    for s in 0..segments {
        let a = TAU * s as f32 / segments as f32;
        let radial = Vec3::new(a.cos(), a.sin(), 0.0);
        for t in 0..tube {
            let b = TAU * t as f32 / tube as f32;
            positions.push(radial * (major + minor * b.cos()) + Vec3::Z * (minor * b.sin()));
        }
    }
    let idx = |s: u32, t: u32| (s % segments) * tube + t % tube;
    let mut faces = Vec::with_capacity((2 * segments * tube) as usize);
    for s in 0..segments {
        for t in 0..tube {
            let (a, b, c, d) = (idx(s, t), idx(s + 1, t), idx(s + 1, t + 1), idx(s, t + 1));
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    mesh_unchecked(positions, faces)
}
