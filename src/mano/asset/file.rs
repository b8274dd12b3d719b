//! Reading, validating and writing MANO asset files (the format is in the
//! parent module's docs).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{bail, Context as _};
use safetensors::{Dtype, SafeTensors};

use super::{ManoAsset, NUM_FACES, NUM_HAND_POSE, WEIGHT_SUM_TOLERANCE};
use crate::ops::lbs::{ManoArrays, NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS};
use crate::tensor_io::write_atomic;

/// The float tensors, their shapes, and where they live in `ManoArrays`.
const FLOAT_TENSORS: [(&str, &[usize]); 5] = [
    ("v_template", &[NUM_VERTS, 3]),
    ("shapedirs", &[NUM_VERTS, 3, NUM_BETAS]),
    ("posedirs", &[NUM_VERTS, 3, NUM_POSE_FEATURES]),
    ("J_regressor", &[NUM_JOINTS, NUM_VERTS]),
    ("weights", &[NUM_VERTS, NUM_JOINTS]),
];
const COMPONENTS_SHAPE: [usize; 2] = [NUM_HAND_POSE, NUM_HAND_POSE];
const MEAN_SHAPE: [usize; 1] = [NUM_HAND_POSE];

impl ManoAsset {
    /// Reads and validates an asset file.
    pub fn load(path: &Path) -> anyhow::Result<ManoAsset> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        ManoAsset::from_bytes(&bytes, &path.display().to_string())
    }

    /// Parses and validates the bytes of an asset file; `source` names the
    /// file in errors.
    pub fn from_bytes(bytes: &[u8], source: &str) -> anyhow::Result<ManoAsset> {
        crate::tensor_io::check_header(bytes).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| {
            anyhow::anyhow!(
                "{source}: not a valid safetensors file ({} bytes; truncated or corrupt?): {e}",
                bytes.len()
            )
        })?;
        let names: Vec<String> = st.names().into_iter().map(|n| n.to_string()).collect();
        let get = |name: &str| {
            st.tensor(name).map_err(|_| {
                let mut have = names.clone();
                have.sort();
                anyhow::anyhow!("{source}: missing tensor {name:?} (the file has {have:?})")
            })
        };
        let mut floats = Vec::new();
        for (name, shape) in FLOAT_TENSORS {
            floats.push(read_floats(source, name, &get(name)?, shape)?);
        }
        let optional = |name: &str, shape: &[usize]| -> anyhow::Result<Option<Vec<f32>>> {
            match st.tensor(name) {
                Ok(view) => read_floats(source, name, &view, shape).map(Some),
                Err(_) => Ok(None),
            }
        };
        let hands_components = optional("hands_components", &COMPONENTS_SHAPE)?;
        let hands_mean = optional("hands_mean", &MEAN_SHAPE)?;

        let parents = read_ints(
            source,
            "kintree_parents",
            &get("kintree_parents")?,
            &[NUM_JOINTS],
        )?
        .into_iter()
        .map(|p| if is_root_marker(p) { -1 } else { p })
        .collect();
        let flat_faces = read_ints(source, "faces", &get("faces")?, &[NUM_FACES, 3])?;
        let mut faces = Vec::with_capacity(NUM_FACES);
        for (f, tri) in flat_faces.chunks(3).enumerate() {
            let mut ids = [0u32; 3];
            for (k, &v) in tri.iter().enumerate() {
                if v < 0 || v >= NUM_VERTS as i64 {
                    bail!(
                        "{source}: tensor \"faces\": face {f} {tri:?} has vertex id {v}, out of \
                         range for {NUM_VERTS} vertices"
                    );
                }
                ids[k] = v as u32;
            }
            faces.push(ids);
        }

        let mut it = floats.into_iter();
        let asset = ManoAsset {
            arrays: ManoArrays {
                v_template: it.next().unwrap(),
                shapedirs: it.next().unwrap(),
                posedirs: it.next().unwrap(),
                j_regressor: it.next().unwrap(),
                weights: it.next().unwrap(),
                parents,
            },
            faces,
            hands_components,
            hands_mean,
        };
        asset.validate(source)?;
        Ok(asset)
    }

    /// Checks sizes, finiteness, magnitudes, faces, the kinematic tree and the skinning
    /// weights; `source` names the asset in errors.
    pub fn validate(&self, source: &str) -> anyhow::Result<()> {
        let a = &self.arrays;
        let mut floats: Vec<(&str, &[usize], &[f32])> = vec![
            ("v_template", FLOAT_TENSORS[0].1, &a.v_template),
            ("shapedirs", FLOAT_TENSORS[1].1, &a.shapedirs),
            ("posedirs", FLOAT_TENSORS[2].1, &a.posedirs),
            ("J_regressor", FLOAT_TENSORS[3].1, &a.j_regressor),
            ("weights", FLOAT_TENSORS[4].1, &a.weights),
        ];
        if let Some(c) = &self.hands_components {
            floats.push(("hands_components", &COMPONENTS_SHAPE, c));
        }
        if let Some(m) = &self.hands_mean {
            floats.push(("hands_mean", &MEAN_SHAPE, m));
        }
        for (name, shape, data) in floats {
            let want: usize = shape.iter().product();
            if data.len() != want {
                bail!(
                    "{source}: tensor {name:?} has {} values; expected shape {shape:?} ({want} values)",
                    data.len()
                );
            }
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                bail!(
                    "{source}: tensor {name:?} has a non-finite value ({}) at index {:?} of shape {shape:?}",
                    data[i],
                    unravel(i, shape)
                );
            }
            let limit = magnitude_limit(name);
            if let Some(i) = data.iter().position(|v| v.abs() > limit) {
                bail!(
                    "{source}: tensor {name:?} has the value {:e} at index {:?} of shape {shape:?}, \
                     beyond ±{limit} (MANO is in metres: a hand spans about 0.2 m)",
                    data[i],
                    unravel(i, shape)
                );
            }
        }
        if self.faces.len() != NUM_FACES {
            bail!(
                "{source}: tensor \"faces\" has {} triangles; expected shape [{NUM_FACES}, 3]",
                self.faces.len()
            );
        }
        for (f, tri) in self.faces.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v as usize >= NUM_VERTS) {
                bail!(
                    "{source}: tensor \"faces\": face {f} {tri:?} has vertex id {v}, out of range \
                     for {NUM_VERTS} vertices"
                );
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                bail!("{source}: tensor \"faces\": face {f} {tri:?} repeats a vertex");
            }
        }
        check_tree(source, &a.parents)?;
        for v in 0..NUM_VERTS {
            let row = &a.weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
            let sum: f32 = row.iter().sum();
            if (sum - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
                bail!(
                    "{source}: tensor \"weights\": row {v} sums to {sum}, not 1 (tolerance \
                     {WEIGHT_SUM_TOLERANCE}): {row:?}"
                );
            }
        }
        Ok(())
    }

    /// The asset as safetensors bytes: floats as f32, `faces` and
    /// `kintree_parents` as i32 (root −1).
    pub fn to_bytes(&self) -> anyhow::Result<Vec<u8>> {
        let a = &self.arrays;
        let faces: Vec<i32> = self.faces.iter().flatten().map(|&v| v as i32).collect();
        let parents: Vec<i32> = a.parents.iter().map(|&p| p as i32).collect();
        let mut tensors: Vec<(&str, Dtype, Vec<usize>, &[u8])> = Vec::new();
        for ((name, shape), data) in FLOAT_TENSORS.iter().zip([
            &a.v_template,
            &a.shapedirs,
            &a.posedirs,
            &a.j_regressor,
            &a.weights,
        ]) {
            tensors.push((name, Dtype::F32, shape.to_vec(), bytemuck::cast_slice(data)));
        }
        tensors.push((
            "kintree_parents",
            Dtype::I32,
            vec![NUM_JOINTS],
            bytemuck::cast_slice(&parents),
        ));
        tensors.push((
            "faces",
            Dtype::I32,
            vec![self.faces.len(), 3],
            bytemuck::cast_slice(&faces),
        ));
        if let Some(c) = &self.hands_components {
            tensors.push((
                "hands_components",
                Dtype::F32,
                COMPONENTS_SHAPE.to_vec(),
                bytemuck::cast_slice(c),
            ));
        }
        if let Some(m) = &self.hands_mean {
            tensors.push((
                "hands_mean",
                Dtype::F32,
                MEAN_SHAPE.to_vec(),
                bytemuck::cast_slice(m),
            ));
        }
        let mut views = BTreeMap::new();
        for (name, dtype, shape, bytes) in tensors {
            let view = safetensors::tensor::TensorView::new(dtype, shape, bytes)
                .map_err(|e| anyhow::anyhow!("tensor {name:?}: {e}"))?;
            views.insert(name.to_string(), view);
        }
        let metadata = HashMap::from([("format".to_string(), "mano".to_string())]);
        safetensors::serialize(views, Some(metadata)).context("serialising the MANO asset")
    }

    /// Validates and writes the asset atomically.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        self.validate(&path.display().to_string())?;
        write_atomic(path, &self.to_bytes()?)
    }
}

/// MANO's `kintree_table` marks the root with 2³²−1 (u32 −1); signed files use −1.
fn is_root_marker(p: i64) -> bool {
    p == -1 || p == u32::MAX as i64
}

fn check_tree(source: &str, parents: &[i64]) -> anyhow::Result<()> {
    if parents.len() != NUM_JOINTS {
        bail!(
            "{source}: tensor \"kintree_parents\" has {} entries; expected [{NUM_JOINTS}]",
            parents.len()
        );
    }
    for (j, &p) in parents.iter().enumerate() {
        let ok = if j == 0 {
            p == -1
        } else {
            (0..j as i64).contains(&p)
        };
        if !ok {
            bail!(
                "{source}: tensor \"kintree_parents\" {parents:?} is not a kinematic tree in MANO \
                 order: joint {j} has parent {p} (joint 0 must be the root, -1, and every other \
                 joint's parent must come before it)"
            );
        }
    }
    Ok(())
}

fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (k, &n) in shape.iter().enumerate().rev() {
        idx[k] = i % n.max(1);
        i /= n.max(1);
    }
    idx
}

fn check_shape(
    source: &str,
    name: &str,
    view: &safetensors::tensor::TensorView,
    shape: &[usize],
) -> anyhow::Result<()> {
    if view.shape() != shape {
        bail!(
            "{source}: tensor {name:?} has shape {:?}; expected {shape:?}",
            view.shape()
        );
    }
    Ok(())
}

fn read_floats(
    source: &str,
    name: &str,
    view: &safetensors::tensor::TensorView,
    shape: &[usize],
) -> anyhow::Result<Vec<f32>> {
    let data = view.data();
    let values: Vec<f32> = match view.dtype() {
        Dtype::F32 => bytemuck::pod_collect_to_vec(data),
        Dtype::F64 => bytemuck::pod_collect_to_vec::<u8, f64>(data)
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, half::f16>(data)
            .into_iter()
            .map(f32::from)
            .collect(),
        Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, half::bf16>(data)
            .into_iter()
            .map(f32::from)
            .collect(),
        other => bail!(
            "{source}: tensor {name:?} has dtype {other:?}; expected a float dtype (F32, F64, F16 or BF16)"
        ),
    };
    check_shape(source, name, view, shape)?;
    Ok(values)
}

fn read_ints(
    source: &str,
    name: &str,
    view: &safetensors::tensor::TensorView,
    shape: &[usize],
) -> anyhow::Result<Vec<i64>> {
    let data = view.data();
    let values: Vec<i64> = match view.dtype() {
        Dtype::I8 => data.iter().map(|&b| b as i8 as i64).collect(),
        Dtype::U8 => data.iter().map(|&b| b as i64).collect(),
        Dtype::I16 => ints::<i16>(data),
        Dtype::U16 => ints::<u16>(data),
        Dtype::I32 => ints::<i32>(data),
        Dtype::U32 => ints::<u32>(data),
        Dtype::I64 => ints::<i64>(data),
        Dtype::U64 => bytemuck::pod_collect_to_vec::<u8, u64>(data)
            .into_iter()
            .map(|v| if v == u64::MAX { -1 } else { v.min(i64::MAX as u64) as i64 })
            .collect(),
        other => bail!(
            "{source}: tensor {name:?} has dtype {other:?}; expected an integer dtype (I32, U32, I64, ...)"
        ),
    };
    check_shape(source, name, view, shape)?;
    Ok(values)
}

fn ints<T: bytemuck::Pod + Into<i64>>(data: &[u8]) -> Vec<i64> {
    bytemuck::pod_collect_to_vec::<u8, T>(data)
        .into_iter()
        .map(Into::into)
        .collect()
}

/// The largest magnitude a MANO array may hold: the template and the
/// blend shapes are in metres (a hand is about 0.2 m across, so 10 m is
/// far beyond any hand, and catches millimetre units); the regressor,
/// skinning weights and PCA basis are O(1) weights.
fn magnitude_limit(name: &str) -> f32 {
    match name {
        "v_template" | "shapedirs" | "posedirs" => 10.0,
        _ => 100.0,
    }
}
