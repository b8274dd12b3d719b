//! Hand meshes with per-vertex colours as Wavefront OBJ (`v x y z r g b`,
//! the common vertex-colour extension that MeshLab and Blender read) and
//! ASCII PLY (`red green blue` uchar properties). Written atomically.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::bail;

use crate::tensor_io::write_atomic;

fn check(vertices: &[f32], faces: &[u32], colors: Option<&[[f32; 3]]>) -> anyhow::Result<usize> {
    if !vertices.len().is_multiple_of(3) || !faces.len().is_multiple_of(3) {
        bail!(
            "mesh: {} vertex values and {} face indices must both be multiples of 3",
            vertices.len(),
            faces.len()
        );
    }
    let n = vertices.len() / 3;
    if let Some(&bad) = faces.iter().find(|&&f| f as usize >= n) {
        bail!("mesh: face index {bad} is out of range for {n} vertices");
    }
    if let Some(c) = colors {
        if c.len() != n {
            bail!("mesh: {} colours for {n} vertices", c.len());
        }
    }
    Ok(n)
}

fn byte(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// OBJ text: one `v` line per vertex (with colour in [0, 1] when given)
/// and one 1-based `f` line per triangle.
pub fn obj_string(
    vertices: &[f32],
    faces: &[u32],
    colors: Option<&[[f32; 3]]>,
) -> anyhow::Result<String> {
    let n = check(vertices, faces, colors)?;
    let mut s = String::with_capacity(n * 48 + faces.len() * 8);
    s.push_str("# latentact hand mesh\n");
    for (i, v) in vertices.chunks_exact(3).enumerate() {
        match colors {
            Some(c) => {
                let c = c[i];
                writeln!(
                    s,
                    "v {} {} {} {:.4} {:.4} {:.4}",
                    v[0], v[1], v[2], c[0], c[1], c[2]
                )?
            }
            None => writeln!(s, "v {} {} {}", v[0], v[1], v[2])?,
        }
    }
    for f in faces.chunks_exact(3) {
        writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
    }
    Ok(s)
}

/// ASCII PLY text with uchar vertex colours (white when none are given).
pub fn ply_string(
    vertices: &[f32],
    faces: &[u32],
    colors: Option<&[[f32; 3]]>,
) -> anyhow::Result<String> {
    let n = check(vertices, faces, colors)?;
    let mut s = String::with_capacity(n * 48 + faces.len() * 8);
    write!(
        s,
        "ply\nformat ascii 1.0\ncomment latentact hand mesh\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        faces.len() / 3
    )?;
    for (i, v) in vertices.chunks_exact(3).enumerate() {
        let c = colors.map_or([1.0; 3], |c| c[i]);
        writeln!(
            s,
            "{} {} {} {} {} {}",
            v[0],
            v[1],
            v[2],
            byte(c[0]),
            byte(c[1]),
            byte(c[2])
        )?;
    }
    for f in faces.chunks_exact(3) {
        writeln!(s, "3 {} {} {}", f[0], f[1], f[2])?;
    }
    Ok(s)
}

/// Writes OBJ or PLY by the path's extension.
pub fn write_mesh(
    path: &Path,
    vertices: &[f32],
    faces: &[u32],
    colors: Option<&[[f32; 3]]>,
) -> anyhow::Result<()> {
    let text = match path.extension().and_then(|e| e.to_str()) {
        Some("obj") => obj_string(vertices, faces, colors)?,
        Some("ply") => ply_string(vertices, faces, colors)?,
        _ => bail!("{}: mesh files must end in .obj or .ply", path.display()),
    };
    write_atomic(path, text.as_bytes())
}
