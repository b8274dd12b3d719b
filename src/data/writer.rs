//! The atomic dataset writer: clips are checked as they arrive and flushed
//! in shards of `shard_size` into a temporary directory beside the target;
//! `finish` writes the manifest last and renames the directory into place,
//! so a crash or an error never leaves a half-written dataset under the real
//! name. Dropping an unfinished writer removes its temporary directory.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{anyhow, bail, Context as _};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

use super::dataset::ClipColumns;
use super::manifest::{fnv1a64, hex64, Manifest, ShardInfo, Taxonomy, MANIFEST_FILE};
use super::splits::{make_splits, Splits};
use super::validate::{check_binary, check_finite, check_labels};
use super::{Clip, ClipLabels, FeatureDims, FORMAT, VERSION};

/// Distinguishes the temporary directories of writers in one process.
static WRITERS: AtomicU64 = AtomicU64::new(0);

/// What a new dataset holds besides its clips.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetSpec {
    pub frames: usize,
    pub dims: FeatureDims,
    pub taxonomy: Taxonomy,
    /// Clips per shard (the last shard may hold fewer).
    pub shard_size: usize,
    /// Seed of `make_splits` when `finish` builds the splits.
    pub split_seed: u64,
    /// Every clip carries `frame_features` [T, image] (else none may).
    pub frame_features: bool,
    pub metadata: BTreeMap<String, String>,
}

impl DatasetSpec {
    /// SPEC feature dims, 256 clips per shard, split seed 0.
    pub fn new(frames: usize, taxonomy: Taxonomy) -> DatasetSpec {
        DatasetSpec {
            frames,
            dims: FeatureDims::default(),
            taxonomy,
            shard_size: 256,
            split_seed: 0,
            frame_features: false,
            metadata: BTreeMap::new(),
        }
    }
}

pub struct DatasetWriter {
    out: PathBuf,
    tmp: PathBuf,
    replace: bool,
    spec: DatasetSpec,
    pending: ClipColumns,
    shards: Vec<ShardInfo>,
    labels: Vec<ClipLabels>,
    finished: bool,
}

impl DatasetWriter {
    /// A writer for a new dataset at `out`, which must not exist yet.
    pub fn create(out: &Path, spec: DatasetSpec) -> anyhow::Result<DatasetWriter> {
        Self::open(out, spec, false)
    }

    /// A writer whose `finish` replaces the dataset at `out`, if there is
    /// one (a directory with a manifest; anything else is left alone and
    /// reported).
    pub fn create_replacing(out: &Path, spec: DatasetSpec) -> anyhow::Result<DatasetWriter> {
        Self::open(out, spec, true)
    }

    fn open(out: &Path, spec: DatasetSpec, replace: bool) -> anyhow::Result<DatasetWriter> {
        let d = &spec.dims;
        if spec.frames == 0
            || spec.shard_size == 0
            || [d.pose, d.vertices, d.image, d.text].contains(&0)
        {
            bail!(
                "dataset spec for {}: frames ({}), shard size ({}) and feature dims ({d:?}) \
                 must be positive",
                out.display(),
                spec.frames,
                spec.shard_size
            );
        }
        spec.taxonomy
            .validate()
            .map_err(|e| anyhow!("dataset spec for {}: {e}", out.display()))?;
        check_target(out, replace)?;
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = out
            .file_name()
            .ok_or_else(|| anyhow!("{}: not a directory name", out.display()))?
            .to_string_lossy()
            .into_owned();
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
        let tmp = parent.join(format!(
            ".{name}.tmp-{}-{}",
            std::process::id(),
            WRITERS.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        Ok(DatasetWriter {
            out: out.to_path_buf(),
            tmp,
            replace,
            pending: ClipColumns::new(spec.frames, spec.dims),
            spec,
            shards: Vec::new(),
            labels: Vec::new(),
            finished: false,
        })
    }

    /// Clips added so far.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Checks the clip (lengths, finite values, 0/1 contacts, ids in the
    /// taxonomy) and queues it; a full shard is written at once.
    pub fn add(&mut self, clip: &Clip) -> anyhow::Result<()> {
        let index = self.labels.len();
        self.check_clip(clip, index)
            .map_err(|e| anyhow!("adding to {}: {e}", self.out.display()))?;
        self.pending.push(clip);
        self.labels.push(clip.labels);
        if self.pending.len() == self.spec.shard_size {
            self.flush()?;
        }
        Ok(())
    }

    fn check_clip(&self, c: &Clip, index: usize) -> Result<(), String> {
        let (t, d) = (self.spec.frames, self.spec.dims);
        let lengths = [
            (
                "trajectory",
                c.trajectory.len(),
                t * d.pose,
                format!("T × pose = {t} × {}", d.pose),
            ),
            (
                "contacts",
                c.contacts.len(),
                t * d.vertices,
                format!("T × vertices = {t} × {}", d.vertices),
            ),
            (
                "contact_points",
                c.contact_points.len(),
                t * 3,
                format!("T × 3 = {t} × 3"),
            ),
            (
                "image_features",
                c.image_features.len(),
                d.image,
                "image dim".into(),
            ),
            (
                "image_features_nohand",
                c.image_features_nohand.len(),
                d.image,
                "image dim".into(),
            ),
            (
                "goal_features",
                c.goal_features.len(),
                d.image,
                "image dim".into(),
            ),
            (
                "goal_features_nohand",
                c.goal_features_nohand.len(),
                d.image,
                "image dim".into(),
            ),
            (
                "text_features",
                c.text_features.len(),
                d.text,
                "text dim".into(),
            ),
        ];
        for (name, got, want, what) in lengths {
            if got != want {
                return Err(format!(
                    "{name}: clip {index}: {got} values, expected {what} = {want}"
                ));
            }
        }
        let frame_len = if self.spec.frame_features {
            t * d.image
        } else {
            0
        };
        if c.frame_features.len() != frame_len {
            return Err(if self.spec.frame_features {
                format!(
                    "frame_features: clip {index}: {} values, expected T × image dim = {t} × {} = \
                     {frame_len}",
                    c.frame_features.len(),
                    d.image
                )
            } else {
                format!(
                    "frame_features: clip {index} has {} values, but the dataset spec stores no \
                     per-frame features",
                    c.frame_features.len()
                )
            });
        }
        let floats: [(&str, &[f32], Option<usize>); 8] = [
            ("trajectory", &c.trajectory, Some(d.pose)),
            ("contact_points", &c.contact_points, Some(3)),
            ("image_features", &c.image_features, None),
            ("image_features_nohand", &c.image_features_nohand, None),
            ("goal_features", &c.goal_features, None),
            ("goal_features_nohand", &c.goal_features_nohand, None),
            ("text_features", &c.text_features, None),
            ("frame_features", &c.frame_features, Some(d.image)),
        ];
        for (name, data, per_frame) in floats {
            check_finite(data, data.len(), per_frame, index).map_err(|e| format!("{name}: {e}"))?;
        }
        check_binary(&c.contacts, c.contacts.len(), Some(d.vertices), index)
            .map_err(|e| format!("contacts: {e}"))?;
        check_labels(&[c.labels], &self.spec.taxonomy, index)
            .map_err(|(tensor, e)| format!("{tensor}: {e}"))?;
        Ok(())
    }

    /// Writes the queued clips as the next shard.
    fn flush(&mut self) -> anyhow::Result<()> {
        let cols = std::mem::replace(
            &mut self.pending,
            ClipColumns::new(self.spec.frames, self.spec.dims),
        );
        let n = cols.len();
        if n == 0 {
            return Ok(());
        }
        let first_clip = self.labels.len() - n;
        let (t, d) = (self.spec.frames, self.spec.dims);
        let ids = |f: fn(&ClipLabels) -> u32| -> Vec<u8> {
            cols.labels
                .iter()
                .flat_map(|l| f(l).to_le_bytes())
                .collect()
        };
        let hand: Vec<u8> = cols.hand_visible.iter().map(|&v| v as u8).collect();
        let floats = |v: &[f32]| bytemuck::cast_slice::<f32, u8>(v).to_vec();
        let mut blobs: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
            (
                "trajectory",
                Dtype::F32,
                vec![n, t, d.pose],
                floats(&cols.trajectory),
            ),
            (
                "contacts",
                Dtype::U8,
                vec![n, t, d.vertices],
                cols.contacts.clone(),
            ),
            (
                "contact_points",
                Dtype::F32,
                vec![n, t, 3],
                floats(&cols.contact_points),
            ),
            (
                "image_features",
                Dtype::F32,
                vec![n, d.image],
                floats(&cols.image_features),
            ),
            (
                "image_features_nohand",
                Dtype::F32,
                vec![n, d.image],
                floats(&cols.image_features_nohand),
            ),
            (
                "goal_features",
                Dtype::F32,
                vec![n, d.image],
                floats(&cols.goal_features),
            ),
            (
                "goal_features_nohand",
                Dtype::F32,
                vec![n, d.image],
                floats(&cols.goal_features_nohand),
            ),
            (
                "text_features",
                Dtype::F32,
                vec![n, d.text],
                floats(&cols.text_features),
            ),
            ("action_id", Dtype::U32, vec![n], ids(|l| l.action)),
            ("object_id", Dtype::U32, vec![n], ids(|l| l.object)),
            ("task_id", Dtype::U32, vec![n], ids(|l| l.task)),
            ("scene_id", Dtype::U32, vec![n], ids(|l| l.scene)),
            ("hand_visible", Dtype::U8, vec![n], hand),
        ];
        if self.spec.frame_features {
            blobs.push((
                "frame_features",
                Dtype::F32,
                vec![n, t, d.image],
                floats(&cols.frame_features),
            ));
        }
        let views = blobs
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                TensorView::new(*dtype, shape.clone(), bytes)
                    .map(|v| (name.to_string(), v))
                    .map_err(|e| anyhow!("shard tensor {name:?}: {e}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let meta = BTreeMap::from([
            ("format".to_string(), format!("{FORMAT}-shard")),
            ("first_clip".to_string(), first_clip.to_string()),
            ("num_clips".to_string(), n.to_string()),
        ]);
        let bytes =
            crate::tensor_io::serialize_sorted(views, &meta).context("serialising a shard")?;
        let file = format!("shard-{:05}.safetensors", self.shards.len());
        write_synced(&self.tmp.join(&file), &bytes)?;
        self.shards.push(ShardInfo {
            file,
            first_clip,
            num_clips: n,
            bytes: bytes.len() as u64,
            fnv1a64: hex64(fnv1a64(&bytes)),
        });
        Ok(())
    }

    /// Writes the last shard and the manifest, with splits from
    /// `make_splits(labels, spec.split_seed)`, and moves the dataset into
    /// place.
    pub fn finish(self) -> anyhow::Result<Manifest> {
        let splits = make_splits(&self.labels, self.spec.split_seed);
        self.finish_with_splits(splits)
    }

    /// As `finish`, with given splits (e.g. the official lists of a real
    /// dataset), which are checked against the clips' labels.
    pub fn finish_with_splits(mut self, splits: Splits) -> anyhow::Result<Manifest> {
        self.flush()?;
        splits
            .validate_against(&self.labels, &self.spec.taxonomy)
            .map_err(|e| anyhow!("{}: {e}", self.out.display()))?;
        let manifest = Manifest {
            format: FORMAT.into(),
            version: VERSION,
            frames: self.spec.frames,
            dims: self.spec.dims,
            num_clips: self.labels.len(),
            shards: std::mem::take(&mut self.shards),
            taxonomy: self.spec.taxonomy.clone(),
            splits,
            frame_features: self.spec.frame_features,
            metadata: self.spec.metadata.clone(),
        };
        manifest
            .validate()
            .map_err(|e| anyhow!("{}: {e}", self.out.display()))?;
        let text = serde_json::to_string_pretty(&manifest).context("serialising the manifest")?;
        write_synced(&self.tmp.join(MANIFEST_FILE), text.as_bytes())?;
        self.commit()?;
        Ok(manifest)
    }

    /// Renames the finished temporary directory to the target (moving an
    /// old dataset aside first, then deleting it).
    fn commit(&mut self) -> anyhow::Result<()> {
        check_target(&self.out, self.replace)?;
        let tmp_name = self.tmp.file_name().unwrap_or_default().to_string_lossy();
        let old = self
            .tmp
            .with_file_name(tmp_name.replacen(".tmp-", ".old-", 1));
        let replacing = self.out.exists();
        if replacing {
            std::fs::rename(&self.out, &old)
                .with_context(|| format!("moving the old {} aside", self.out.display()))?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.out) {
            if replacing {
                let _ = std::fs::rename(&old, &self.out);
            }
            return Err(e).with_context(|| {
                format!("renaming {} to {}", self.tmp.display(), self.out.display())
            });
        }
        self.finished = true;
        if replacing {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("removing the old dataset {}", old.display()))?;
        }
        if let Some(parent) = self.out.parent().filter(|p| !p.as_os_str().is_empty()) {
            // Make the rename durable; not every platform can open a directory.
            if let Ok(dir) = std::fs::File::open(parent) {
                let _ = dir.sync_all();
            }
        }
        Ok(())
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// `out` must not exist, or (when replacing) be a latentact dataset: a
/// directory whose manifest validates and that holds nothing but that
/// manifest and the shards it lists, so replacing it deletes no file the
/// writer did not write.
fn check_target(out: &Path, replace: bool) -> anyhow::Result<()> {
    let meta = match std::fs::symlink_metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("checking {}", out.display())),
        Ok(m) => m,
    };
    if !replace {
        bail!(
            "{} already exists; write the dataset elsewhere or replace it explicitly",
            out.display()
        );
    }
    if !meta.is_dir() {
        bail!(
            "{} exists and is not a directory; refusing to replace it",
            out.display()
        );
    }
    if !out.join(MANIFEST_FILE).is_file() {
        bail!(
            "{} exists and is not a latentact dataset (no {MANIFEST_FILE}); refusing to replace it",
            out.display()
        );
    }
    let manifest = Manifest::read(out).map_err(|e| {
        anyhow!(
            "{} exists and is not a valid latentact dataset ({e:#}); refusing to replace it",
            out.display()
        )
    })?;
    let ours: std::collections::BTreeSet<&str> = manifest
        .shards
        .iter()
        .map(|s| s.file.as_str())
        .chain([MANIFEST_FILE])
        .collect();
    let mut foreign = Vec::new();
    for entry in std::fs::read_dir(out).with_context(|| format!("listing {}", out.display()))? {
        let entry = entry.with_context(|| format!("listing {}", out.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let plain = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
        if !plain || !ours.contains(name.as_str()) {
            foreign.push(name);
        }
    }
    if !foreign.is_empty() {
        foreign.sort();
        bail!(
            "{} holds files that are not part of its dataset ({}); refusing to replace it \
             (move them elsewhere first)",
            out.display(),
            foreign.join(", ")
        );
    }
    Ok(())
}

fn write_synced(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut f =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("writing {}", path.display()))
}
