//! The validating reader: `Dataset::open` reads the manifest and every
//! shard into memory (contacts stay u8), checking every shape, dtype and
//! value against the manifest, and the splits against the labels. Errors
//! name the file, the tensor and the dataset clip index.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context as _};
use safetensors::{Dtype, SafeTensors};

use super::batch::{Batches, ClipBatch};
use super::manifest::{fnv1a64, hex64, Manifest, MANIFEST_FILE};
use super::splits::{Split, SplitKind};
use super::validate::{check_binary, check_finite, check_labels};
use super::{Clip, ClipLabels, FeatureDims};

/// The tensors of every shard, in the order the writer stores them.
pub const TENSORS: [&str; 13] = [
    "trajectory",
    "contacts",
    "contact_points",
    "image_features",
    "image_features_nohand",
    "goal_features",
    "goal_features_nohand",
    "text_features",
    "action_id",
    "object_id",
    "task_id",
    "scene_id",
    "hand_visible",
];

/// Clips stored column-wise: each field is the clips' data concatenated.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipColumns {
    pub frames: usize,
    pub dims: FeatureDims,
    /// [N, T, pose]
    pub trajectory: Vec<f32>,
    /// [N, T, vertices]
    pub contacts: Vec<u8>,
    /// [N, T, 3]
    pub contact_points: Vec<f32>,
    /// [N, image] each.
    pub image_features: Vec<f32>,
    pub image_features_nohand: Vec<f32>,
    pub goal_features: Vec<f32>,
    pub goal_features_nohand: Vec<f32>,
    /// [N, text]
    pub text_features: Vec<f32>,
    /// `[N]`
    pub labels: Vec<ClipLabels>,
    /// `[N]`
    pub hand_visible: Vec<bool>,
    /// [N, T, image], or empty in a dataset without per-frame features.
    pub frame_features: Vec<f32>,
}

impl ClipColumns {
    pub fn new(frames: usize, dims: FeatureDims) -> ClipColumns {
        ClipColumns {
            frames,
            dims,
            trajectory: Vec::new(),
            contacts: Vec::new(),
            contact_points: Vec::new(),
            image_features: Vec::new(),
            image_features_nohand: Vec::new(),
            goal_features: Vec::new(),
            goal_features_nohand: Vec::new(),
            text_features: Vec::new(),
            labels: Vec::new(),
            hand_visible: Vec::new(),
            frame_features: Vec::new(),
        }
    }

    /// Whether the clips carry per-frame image features.
    pub fn has_frame_features(&self) -> bool {
        !self.frame_features.is_empty()
    }

    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Appends a clip whose lengths match `frames` and `dims` (the writer
    /// checks them first).
    pub fn push(&mut self, c: &Clip) {
        self.trajectory.extend_from_slice(&c.trajectory);
        self.contacts.extend_from_slice(&c.contacts);
        self.contact_points.extend_from_slice(&c.contact_points);
        self.image_features.extend_from_slice(&c.image_features);
        self.image_features_nohand
            .extend_from_slice(&c.image_features_nohand);
        self.goal_features.extend_from_slice(&c.goal_features);
        self.goal_features_nohand
            .extend_from_slice(&c.goal_features_nohand);
        self.text_features.extend_from_slice(&c.text_features);
        self.labels.push(c.labels);
        self.hand_visible.push(c.hand_visible);
        self.frame_features.extend_from_slice(&c.frame_features);
    }

    pub fn append(&mut self, mut o: ClipColumns) {
        self.trajectory.append(&mut o.trajectory);
        self.contacts.append(&mut o.contacts);
        self.contact_points.append(&mut o.contact_points);
        self.image_features.append(&mut o.image_features);
        self.image_features_nohand
            .append(&mut o.image_features_nohand);
        self.goal_features.append(&mut o.goal_features);
        self.goal_features_nohand
            .append(&mut o.goal_features_nohand);
        self.text_features.append(&mut o.text_features);
        self.labels.append(&mut o.labels);
        self.hand_visible.append(&mut o.hand_visible);
        self.frame_features.append(&mut o.frame_features);
    }

    /// A copy of clip `i`.
    pub fn clip(&self, i: usize) -> Clip {
        let (t, d) = (self.frames, self.dims);
        let slice = |v: &[f32], w: usize| v[i * w..(i + 1) * w].to_vec();
        Clip {
            trajectory: slice(&self.trajectory, t * d.pose),
            contacts: self.contacts[i * t * d.vertices..(i + 1) * t * d.vertices].to_vec(),
            contact_points: slice(&self.contact_points, t * 3),
            image_features: slice(&self.image_features, d.image),
            image_features_nohand: slice(&self.image_features_nohand, d.image),
            goal_features: slice(&self.goal_features, d.image),
            goal_features_nohand: slice(&self.goal_features_nohand, d.image),
            text_features: slice(&self.text_features, d.text),
            labels: self.labels[i],
            hand_visible: self.hand_visible[i],
            frame_features: if self.has_frame_features() {
                slice(&self.frame_features, t * d.image)
            } else {
                Vec::new()
            },
        }
    }
}

/// One parsed shard and where it came from, for error messages.
struct ShardTensors<'a> {
    path: &'a Path,
    st: SafeTensors<'a>,
    clips: usize,
    first_clip: usize,
}

impl ShardTensors<'_> {
    fn err(&self, name: &str, msg: impl std::fmt::Display) -> anyhow::Error {
        anyhow!("{}: tensor {name:?}: {msg}", self.path.display())
    }

    /// The tensor's bytes after checking its dtype is one of `dtypes` and
    /// its shape is `shape` (`what` names the axes for the message).
    fn view(
        &self,
        name: &str,
        dtypes: &[Dtype],
        shape: &[usize],
        what: &str,
    ) -> anyhow::Result<(Dtype, &[u8])> {
        let view = self.st.tensor(name).map_err(|_| {
            let mut have = self.st.names();
            have.sort();
            anyhow!(
                "{}: tensor {name:?} is missing (the shard has {have:?})",
                self.path.display()
            )
        })?;
        if !dtypes.contains(&view.dtype()) {
            return Err(self.err(
                name,
                format!("dtype is {:?}, expected {:?}", view.dtype(), dtypes[0]),
            ));
        }
        if view.shape() != shape {
            return Err(self.err(
                name,
                format!("shape is {:?}, expected {shape:?} ({what})", view.shape()),
            ));
        }
        Ok((view.dtype(), view.data()))
    }

    fn floats(
        &self,
        name: &str,
        shape: &[usize],
        what: &str,
        per_frame: Option<usize>,
    ) -> anyhow::Result<Vec<f32>> {
        let (_, bytes) = self.view(name, &[Dtype::F32], shape, what)?;
        let data: Vec<f32> = bytemuck::pod_collect_to_vec(bytes);
        let per_clip = shape[1..].iter().product::<usize>().max(1);
        check_finite(&data, per_clip, per_frame, self.first_clip).map_err(|e| self.err(name, e))?;
        Ok(data)
    }

    fn flags(
        &self,
        name: &str,
        shape: &[usize],
        what: &str,
        per_frame: Option<usize>,
    ) -> anyhow::Result<Vec<u8>> {
        let (_, bytes) = self.view(name, &[Dtype::U8, Dtype::BOOL], shape, what)?;
        let per_clip = shape[1..].iter().product::<usize>().max(1);
        check_binary(bytes, per_clip, per_frame, self.first_clip).map_err(|e| self.err(name, e))?;
        Ok(bytes.to_vec())
    }

    fn ids(&self, name: &str) -> anyhow::Result<Vec<u32>> {
        let (dtype, bytes) =
            self.view(name, &[Dtype::U32, Dtype::I32], &[self.clips], "N clips")?;
        let raw: Vec<u32> = bytemuck::pod_collect_to_vec(bytes);
        if dtype == Dtype::I32 {
            if let Some(i) = raw.iter().position(|&v| (v as i32) < 0) {
                return Err(self.err(
                    name,
                    format!(
                        "clip {}: negative id {}",
                        self.first_clip + i,
                        raw[i] as i32
                    ),
                ));
            }
        }
        Ok(raw)
    }
}

/// Reads and validates shard `k` of the dataset in `dir`: byte length and
/// checksum against the manifest, then every tensor's dtype, shape and
/// values.
pub fn read_shard(dir: &Path, manifest: &Manifest, k: usize) -> anyhow::Result<ClipColumns> {
    let info = manifest.shards.get(k).ok_or_else(|| {
        anyhow!(
            "shard {k} does not exist ({} shards)",
            manifest.shards.len()
        )
    })?;
    let path = dir.join(&info.file);
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() as u64 != info.bytes {
        bail!(
            "{}: {} bytes, but the manifest says {} (truncated or rewritten?)",
            path.display(),
            bytes.len(),
            info.bytes
        );
    }
    let sum = hex64(fnv1a64(&bytes));
    if sum != info.fnv1a64 {
        bail!(
            "{}: checksum {sum} does not match the manifest's {} (the file is corrupt or \
             was replaced)",
            path.display(),
            info.fnv1a64
        );
    }
    parse_shard(&bytes, &path, manifest, k)
}

/// Parses and validates the bytes of shard `k` (its size and checksum
/// already checked): every tensor's dtype, shape and values.
pub fn parse_shard(
    bytes: &[u8],
    path: &Path,
    manifest: &Manifest,
    k: usize,
) -> anyhow::Result<ClipColumns> {
    let info = manifest.shards.get(k).ok_or_else(|| {
        anyhow!(
            "shard {k} does not exist ({} shards)",
            manifest.shards.len()
        )
    })?;
    crate::tensor_io::check_header(bytes).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        anyhow!(
            "{}: not a valid safetensors file, truncated or corrupt ({e})",
            path.display()
        )
    })?;
    let (n, t, d) = (info.num_clips, manifest.frames, manifest.dims);
    let s = ShardTensors {
        path,
        st,
        clips: n,
        first_clip: info.first_clip,
    };
    let per_frame = "N clips, T frames, ";
    let mut cols = ClipColumns::new(t, d);
    cols.trajectory = s.floats(
        "trajectory",
        &[n, t, d.pose],
        &format!("{per_frame}pose dim"),
        Some(d.pose),
    )?;
    cols.contacts = s.flags(
        "contacts",
        &[n, t, d.vertices],
        &format!("{per_frame}vertices"),
        Some(d.vertices),
    )?;
    cols.contact_points = s.floats(
        "contact_points",
        &[n, t, 3],
        &format!("{per_frame}xyz"),
        Some(3),
    )?;
    let image = [n, d.image];
    cols.image_features = s.floats("image_features", &image, "N clips, image dim", None)?;
    cols.image_features_nohand =
        s.floats("image_features_nohand", &image, "N clips, image dim", None)?;
    cols.goal_features = s.floats("goal_features", &image, "N clips, image dim", None)?;
    cols.goal_features_nohand =
        s.floats("goal_features_nohand", &image, "N clips, image dim", None)?;
    cols.text_features = s.floats("text_features", &[n, d.text], "N clips, text dim", None)?;
    let (action, object, task, scene) = (
        s.ids("action_id")?,
        s.ids("object_id")?,
        s.ids("task_id")?,
        s.ids("scene_id")?,
    );
    cols.labels = (0..n)
        .map(|i| ClipLabels {
            action: action[i],
            object: object[i],
            task: task[i],
            scene: scene[i],
        })
        .collect();
    check_labels(&cols.labels, &manifest.taxonomy, info.first_clip)
        .map_err(|(tensor, msg)| s.err(tensor, msg))?;
    cols.hand_visible = s
        .flags("hand_visible", &[n], "N clips", None)?
        .into_iter()
        .map(|v| v == 1)
        .collect();
    if manifest.frame_features {
        cols.frame_features = s.floats(
            "frame_features",
            &[n, t, d.image],
            &format!("{per_frame}image dim"),
            Some(d.image),
        )?;
    }
    Ok(cols)
}

/// A dataset in memory.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub clips: ClipColumns,
}

impl Dataset {
    /// Reads and validates everything: the manifest on its own, every shard
    /// against it, and every split against the labels.
    pub fn open(dir: &Path) -> anyhow::Result<Dataset> {
        let manifest = Manifest::read(dir)?;
        let mut clips = ClipColumns::new(manifest.frames, manifest.dims);
        for k in 0..manifest.shards.len() {
            clips.append(read_shard(dir, &manifest, k)?);
        }
        manifest
            .splits
            .validate_against(&clips.labels, &manifest.taxonomy)
            .map_err(|e| anyhow!("{}: {e}", dir.join(MANIFEST_FILE).display()))?;
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
            clips,
        })
    }

    pub fn len(&self) -> usize {
        self.clips.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    pub fn frames(&self) -> usize {
        self.manifest.frames
    }

    pub fn dims(&self) -> FeatureDims {
        self.manifest.dims
    }

    pub fn labels(&self) -> &[ClipLabels] {
        &self.clips.labels
    }

    pub fn clip(&self, i: usize) -> Clip {
        self.clips.clip(i)
    }

    pub fn split(&self, kind: SplitKind) -> anyhow::Result<&Split> {
        self.manifest.splits.get(kind)
    }

    /// The listed clips as one host batch, in the order given.
    pub fn batch(&self, clips: &[u32]) -> ClipBatch {
        ClipBatch::gather(&self.clips, clips)
    }

    /// Batches of `batch_size` over `clips` (e.g. `&split.train`), in a
    /// shuffled order that depends only on `shuffle_seed` (pass
    /// seed + epoch for a new order each epoch), or in the given order for
    /// None. With `drop_last` a final short batch is left out. Panics on a
    /// zero batch size or a clip index out of range (split indices are
    /// checked when the dataset is opened).
    pub fn batches<'a>(
        &'a self,
        clips: &[u32],
        batch_size: usize,
        shuffle_seed: Option<u64>,
        drop_last: bool,
    ) -> Batches<'a> {
        Batches::new(&self.clips, clips, batch_size, shuffle_seed, drop_last)
    }
}
