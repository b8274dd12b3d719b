//! A `ClipBatch` as one safetensors file: how a few clips travel to a web
//! page (and back into a test) without the dataset directory.
//!
//! One tensor per field, shapes as the field comments of `ClipBatch` give;
//! `clips`, `labels` ([B, 4]: action, object, task, scene) and
//! `hand_visible` are u32; `frame_features` [B, T, image] is there only when
//! the batch has it. Frames and feature widths come from the shapes.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context as _};

use super::{ClipBatch, ClipLabels, FeatureDims};
use crate::tensor_io::{parse_safetensors, safetensors_bytes, HostTensor};

/// The float tensors: the dataset shards' first eight, under the same names.
const F32_FIELDS: &[&str] = super::dataset::TENSORS.split_at(8).0;

impl ClipBatch {
    /// The batch as safetensors bytes ([`ClipBatch::from_safetensors`] reads them).
    pub fn to_safetensors(&self) -> anyhow::Result<Vec<u8>> {
        let (b, t, d) = (self.len(), self.frames, self.dims);
        let f32t = |shape: Vec<usize>, data: &[f32]| HostTensor::F32 {
            shape,
            data: data.to_vec(),
        };
        let mut out = BTreeMap::new();
        let shapes = [
            vec![b, t, d.pose],
            vec![b, t, d.vertices],
            vec![b, t, 3],
            vec![b, d.image],
            vec![b, d.image],
            vec![b, d.image],
            vec![b, d.image],
            vec![b, d.text],
        ];
        for ((name, shape), data) in F32_FIELDS.iter().zip(shapes).zip(self.f32_fields()) {
            out.insert(name.to_string(), f32t(shape, data));
        }
        out.insert(
            "clips".into(),
            HostTensor::U32 {
                shape: vec![b],
                data: self.clips.clone(),
            },
        );
        out.insert(
            "labels".into(),
            HostTensor::U32 {
                shape: vec![b, 4],
                data: self
                    .labels
                    .iter()
                    .flat_map(|l| [l.action, l.object, l.task, l.scene])
                    .collect(),
            },
        );
        out.insert(
            "hand_visible".into(),
            HostTensor::U32 {
                shape: vec![b],
                data: self.hand_visible.iter().map(|&v| v as u32).collect(),
            },
        );
        if self.has_frame_features() {
            out.insert(
                "frame_features".into(),
                f32t(vec![b, t, d.image], &self.frame_features),
            );
        }
        safetensors_bytes(&out)
    }

    /// Reads what [`ClipBatch::to_safetensors`] wrote; `source` names the
    /// bytes in errors, which name the tensor and shape at fault.
    pub fn from_safetensors(bytes: &[u8], source: &str) -> anyhow::Result<ClipBatch> {
        let mut tensors = parse_safetensors(bytes, Path::new(source))?;
        let mut take = |name: &str| {
            tensors
                .remove(name)
                .with_context(|| format!("{source}: no tensor {name:?} (a clip batch needs it)"))
        };
        let f32s = |t: HostTensor, name: &str| match t {
            HostTensor::F32 { shape, data } => Ok((shape, data)),
            HostTensor::U32 { shape, .. } => {
                bail!("{source}: tensor {name:?} {shape:?} is an integer tensor, not f32")
            }
        };
        let u32s = |t: HostTensor, name: &str| match t {
            HostTensor::U32 { shape, data } => Ok((shape, data)),
            HostTensor::F32 { shape, .. } => {
                bail!("{source}: tensor {name:?} {shape:?} is f32, not an integer tensor")
            }
        };
        let (traj_shape, trajectory) = f32s(take("trajectory")?, "trajectory")?;
        let [b, frames, pose] = traj_shape[..] else {
            bail!(
                "{source}: tensor \"trajectory\" has shape {traj_shape:?}, expected [B, T, pose]"
            );
        };
        let mut fields = vec![trajectory];
        let mut widths = Vec::new();
        for (i, name) in F32_FIELDS.iter().enumerate().skip(1) {
            let (shape, data) = f32s(take(name)?, name)?;
            // contacts and contact points are per frame, the features per clip.
            let ok = match shape[..] {
                [sb, st, _] if i < 3 => sb == b && st == frames,
                [sb, _] if i >= 3 => sb == b,
                _ => false,
            };
            if !ok {
                let want = if i < 3 { "[B, T, width]" } else { "[B, width]" };
                bail!(
                    "{source}: tensor {name:?} has shape {shape:?}, expected {want} with \
                     B = {b}, T = {frames}"
                );
            }
            widths.push(*shape.last().unwrap_or(&0));
            fields.push(data);
        }
        let dims = FeatureDims {
            pose,
            vertices: widths[0],
            image: widths[2],
            text: widths[6],
        };
        if widths[1] != 3 || widths[3..6].iter().any(|&w| w != dims.image) {
            bail!(
                "{source}: contact points must be [B, T, 3] and every image-feature tensor [B, {}]",
                dims.image
            );
        }
        let (clip_shape, clips) = u32s(take("clips")?, "clips")?;
        let (label_shape, labels) = u32s(take("labels")?, "labels")?;
        let (vis_shape, visible) = u32s(take("hand_visible")?, "hand_visible")?;
        if clip_shape != [b] || label_shape != [b, 4] || vis_shape != [b] {
            bail!(
                "{source}: clips {clip_shape:?}, labels {label_shape:?} and hand_visible \
                 {vis_shape:?} must be [{b}], [{b}, 4] and [{b}]"
            );
        }
        let frame_features = match tensors.remove("frame_features") {
            None => Vec::new(),
            Some(t) => {
                let (shape, data) = f32s(t, "frame_features")?;
                if shape != [b, frames, dims.image] {
                    bail!(
                        "{source}: tensor \"frame_features\" has shape {shape:?}, expected \
                         [{b}, {frames}, {}]",
                        dims.image
                    );
                }
                data
            }
        };
        if let Some(extra) = tensors.keys().next() {
            bail!("{source}: unexpected tensor {extra:?} in a clip batch");
        }
        let mut fields = fields.into_iter();
        let mut next = || fields.next().expect("eight float fields");
        let trajectory = next();
        let contacts = next();
        Ok(ClipBatch {
            clips,
            frames,
            dims,
            trajectory,
            raw_trajectory: None,
            contact_known: super::batch::known_contacts(&contacts, dims.vertices),
            contacts,
            contact_points: next(),
            image_features: next(),
            image_features_nohand: next(),
            goal_features: next(),
            goal_features_nohand: next(),
            text_features: next(),
            labels: labels
                .chunks_exact(4)
                .map(|l| ClipLabels {
                    action: l[0],
                    object: l[1],
                    task: l[2],
                    scene: l[3],
                })
                .collect(),
            hand_visible: visible.iter().map(|&v| v != 0).collect(),
            frame_features,
        })
    }

    fn f32_fields(&self) -> [&[f32]; 8] {
        [
            &self.trajectory,
            &self.contacts,
            &self.contact_points,
            &self.image_features,
            &self.image_features_nohand,
            &self.goal_features,
            &self.goal_features_nohand,
            &self.text_features,
        ]
    }
}
