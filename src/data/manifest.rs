//! The dataset manifest (`manifest.json`): everything about a dataset except
//! the tensors, and the checks that need no shard.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use super::splits::Splits;
use super::{FeatureDims, FORMAT, VERSION};

pub const MANIFEST_FILE: &str = "manifest.json";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always `FORMAT`.
    pub format: String,
    pub version: u32,
    /// T, frames per clip.
    pub frames: usize,
    pub dims: FeatureDims,
    pub num_clips: usize,
    /// In clip order: shard k holds clips [first_clip, first_clip + num_clips).
    pub shards: Vec<ShardInfo>,
    pub taxonomy: Taxonomy,
    pub splits: Splits,
    /// Whether every shard holds `frame_features` [N, T, image] (absent in
    /// manifests written before the field: false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub frame_features: bool,
    /// Free-form provenance (generator, seeds, source dataset ...).
    #[serde(default)]
    pub metadata: BTreeMap<String, String>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// A file name inside the dataset directory.
    pub file: String,
    pub first_clip: usize,
    pub num_clips: usize,
    /// File size, which catches truncation before parsing.
    pub bytes: u64,
    /// `fnv1a64` of the whole file, 16 lower-case hex digits.
    pub fnv1a64: String,
}

/// Names of the label ids. A task is an (object, action) pair.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Taxonomy {
    pub actions: Vec<String>,
    pub objects: Vec<String>,
    pub tasks: Vec<Task>,
    pub scenes: Vec<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Task {
    pub object: u32,
    pub action: u32,
}

impl Taxonomy {
    /// "open bottle" style name of a task (action, then object).
    pub fn task_name(&self, task: u32) -> String {
        match self.tasks.get(task as usize) {
            Some(t) => format!(
                "{} {}",
                self.actions
                    .get(t.action as usize)
                    .map_or("?", |s| s.as_str()),
                self.objects
                    .get(t.object as usize)
                    .map_or("?", |s| s.as_str())
            ),
            None => format!("task {task}"),
        }
    }

    /// The id of task (object, action), if listed.
    pub fn task_id(&self, object: u32, action: u32) -> Option<u32> {
        self.tasks
            .iter()
            .position(|t| t.object == object && t.action == action)
            .map(|i| i as u32)
    }

    /// Names unique and non-empty, tasks unique and referring to listed
    /// actions and objects.
    pub fn validate(&self) -> Result<(), String> {
        for (what, names) in [
            ("actions", &self.actions),
            ("objects", &self.objects),
            ("scenes", &self.scenes),
        ] {
            let mut seen = BTreeSet::new();
            for (i, n) in names.iter().enumerate() {
                if n.is_empty() {
                    return Err(format!("taxonomy {what}[{i}] has an empty name"));
                }
                if !seen.insert(n) {
                    return Err(format!("taxonomy {what}[{i}] {n:?} is listed twice"));
                }
            }
        }
        let mut seen = BTreeSet::new();
        for (i, t) in self.tasks.iter().enumerate() {
            if t.object as usize >= self.objects.len() || t.action as usize >= self.actions.len() {
                return Err(format!(
                    "taxonomy tasks[{i}] = (object {}, action {}) is out of range \
                     ({} objects, {} actions)",
                    t.object,
                    t.action,
                    self.objects.len(),
                    self.actions.len()
                ));
            }
            if !seen.insert(*t) {
                return Err(format!(
                    "taxonomy tasks[{i}] {:?} is listed twice",
                    self.task_name(i as u32)
                ));
            }
        }
        Ok(())
    }
}

/// FNV-1a, 64-bit, over every byte: the shard checksum. Not cryptographic;
/// it catches truncation, bit rot and a shard swapped for another.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

pub(crate) fn hex64(v: u64) -> String {
    format!("{v:016x}")
}

impl Manifest {
    /// Reads `dir/manifest.json` and checks it on its own (see `validate`).
    pub fn read(dir: &Path) -> anyhow::Result<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (is {} a latentact dataset?)",
                path.display(),
                dir.display()
            )
        })?;
        Manifest::parse(text.as_bytes(), &path)
    }

    /// Parses and validates manifest JSON (`path` names it in errors).
    pub fn parse(text: &[u8], path: &Path) -> anyhow::Result<Manifest> {
        let m: Manifest = serde_json::from_slice(text)
            .with_context(|| format!("{}: not a valid manifest", path.display()))?;
        m.validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(m)
    }

    /// Writes `dir/manifest.json` (pretty JSON) through a temporary file.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(self).context("serialising the manifest")?;
        crate::tensor_io::write_atomic(&dir.join(MANIFEST_FILE), text.as_bytes())
    }

    /// The checks that need no shard: format and version, sizes, shards
    /// contiguous from clip 0 and covering `num_clips`, shard file names
    /// plain, the taxonomy, and split indices in range and disjoint.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!("format is {:?}, expected {FORMAT:?}", self.format));
        }
        if self.version == 0 || self.version > VERSION {
            return Err(format!(
                "format version {} is not supported (this build reads 1..={VERSION})",
                self.version
            ));
        }
        let d = &self.dims;
        if self.frames == 0 || d.pose == 0 || d.vertices == 0 || d.image == 0 || d.text == 0 {
            return Err(format!(
                "frames ({}) and every feature dim ({d:?}) must be positive",
                self.frames
            ));
        }
        let mut next = 0;
        let mut files = BTreeSet::new();
        for (k, s) in self.shards.iter().enumerate() {
            let plain = !s.file.is_empty()
                && !s.file.contains(['/', '\\'])
                && s.file != "."
                && s.file != ".."
                && s.file != MANIFEST_FILE;
            if !plain {
                return Err(format!(
                    "shard {k}: file name {:?} must be a plain file name in the dataset directory",
                    s.file
                ));
            }
            if !files.insert(&s.file) {
                return Err(format!("shard {k}: file {:?} is listed twice", s.file));
            }
            if s.first_clip != next {
                return Err(format!(
                    "shard {k} ({}) starts at clip {}, expected {next} (shards must be \
                     contiguous, in clip order)",
                    s.file, s.first_clip
                ));
            }
            if s.num_clips == 0 {
                return Err(format!("shard {k} ({}) holds no clips", s.file));
            }
            if s.fnv1a64.len() != 16 || u64::from_str_radix(&s.fnv1a64, 16).is_err() {
                return Err(format!(
                    "shard {k} ({}): checksum {:?} is not 16 hex digits",
                    s.file, s.fnv1a64
                ));
            }
            next = next.checked_add(s.num_clips).ok_or_else(|| {
                format!(
                    "shard {k} ({}): {} clips overflow the clip count",
                    s.file, s.num_clips
                )
            })?;
        }
        if next != self.num_clips {
            return Err(format!(
                "the shards hold {next} clips, num_clips says {}",
                self.num_clips
            ));
        }
        self.taxonomy.validate()?;
        self.splits.validate_indices(self.num_clips)?;
        Ok(())
    }
}
