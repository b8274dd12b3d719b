//! The dataset format (SPEC §5): writer/reader round trip, atomic writing,
//! one test per reader rejection (each crafts a bad shard or manifest and
//! checks that the error names the file, tensor and clip), the four
//! generalisation splits and seeded batching. No device needed.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use latentact::data::{
    fnv1a64, make_splits, Clip, ClipLabels, Dataset, DatasetSpec, DatasetWriter, FeatureDims,
    Manifest, SplitKind, Task, Taxonomy,
};
use safetensors::{Dtype, SafeTensors};

// ---- fixtures -----------------------------------------------------------------

/// A fresh empty directory for one test, removed when dropped.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        // The per-process parent goes with the last test's directory.
        if let Some(parent) = self.0.parent() {
            let _ = std::fs::remove_dir(parent);
        }
    }
}

fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir()
        .join(format!("latentact-dataset-tests-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

fn taxonomy() -> Taxonomy {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let objects = names(&["mug", "bottle", "jar", "box", "door", "lid"]);
    let actions = names(&["grab", "open", "pour", "press", "screw"]);
    // Every (object, action) with (object + action) % 3 != 0: 20 tasks.
    let mut tasks = Vec::new();
    for o in 0..objects.len() as u32 {
        for a in 0..actions.len() as u32 {
            if (o + a) % 3 != 0 {
                tasks.push(Task {
                    object: o,
                    action: a,
                });
            }
        }
    }
    Taxonomy {
        actions,
        objects,
        tasks,
        scenes: names(&["kitchen", "office"]),
    }
}

/// Deterministic values (xorshift) in [-1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn clip(i: usize, frames: usize, dims: FeatureDims, tax: &Taxonomy) -> Clip {
    let seed = i as u64 * 31 + 7;
    let task = (i * 7) % tax.tasks.len();
    let t = tax.tasks[task];
    Clip {
        trajectory: values(frames * dims.pose, seed),
        contacts: values(frames * dims.vertices, seed + 1)
            .iter()
            .map(|&v| (v > 0.5) as u8)
            .collect(),
        contact_points: values(frames * 3, seed + 2),
        image_features: values(dims.image, seed + 3),
        image_features_nohand: values(dims.image, seed + 4),
        goal_features: values(dims.image, seed + 5),
        goal_features_nohand: values(dims.image, seed + 6),
        text_features: values(dims.text, seed + 7),
        labels: ClipLabels {
            action: t.action,
            object: t.object,
            task: task as u32,
            scene: i.is_multiple_of(3) as u32,
        },
        hand_visible: i.is_multiple_of(2),
        frame_features: Vec::new(),
    }
}

const FRAMES: usize = 4;

fn spec(shard_size: usize) -> DatasetSpec {
    let mut s = DatasetSpec::new(FRAMES, taxonomy());
    s.shard_size = shard_size;
    s.split_seed = 3;
    s.metadata
        .insert("generator".into(), "tests/dataset.rs".into());
    s
}

fn clips(n: usize) -> Vec<Clip> {
    let tax = taxonomy();
    (0..n)
        .map(|i| clip(i, FRAMES, FeatureDims::default(), &tax))
        .collect()
}

/// 11 clips in shards of 4, 4 and 3.
fn write_dataset(dir: &Path) -> Vec<Clip> {
    let all = clips(11);
    let mut w = DatasetWriter::create(dir, spec(4)).unwrap();
    for c in &all {
        w.add(c).unwrap();
    }
    w.finish().unwrap();
    all
}

type Blobs = BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>;

/// Rewrites shard `k` through `edit` and updates its length and checksum in
/// the manifest, so that the reader gets past those checks to the tensors.
fn rewrite_shard(dir: &Path, k: usize, edit: impl FnOnce(&mut Blobs)) {
    let mut m = Manifest::read(dir).unwrap();
    let path = dir.join(&m.shards[k].file);
    let bytes = std::fs::read(&path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut blobs: Blobs = st
        .tensors()
        .into_iter()
        .map(|(name, v)| (name, (v.dtype(), v.shape().to_vec(), v.data().to_vec())))
        .collect();
    edit(&mut blobs);
    let views: Vec<_> = blobs
        .iter()
        .map(|(name, (dtype, shape, data))| {
            (
                name.clone(),
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), data).unwrap(),
            )
        })
        .collect();
    let out = safetensors::serialize(views, None).unwrap();
    std::fs::write(&path, &out).unwrap();
    reseal(dir, &mut m, k, &out);
}

fn reseal(dir: &Path, m: &mut Manifest, k: usize, bytes: &[u8]) {
    m.shards[k].bytes = bytes.len() as u64;
    m.shards[k].fnv1a64 = format!("{:016x}", fnv1a64(bytes));
    m.write(dir).unwrap();
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[track_caller]
fn open_err(dir: &Path) -> String {
    match Dataset::open(dir) {
        Ok(_) => panic!("{} opened, but should have been rejected", dir.display()),
        Err(e) => format!("{e:#}"),
    }
}

#[track_caller]
fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "error {msg:?} does not mention {p:?}");
    }
}

// ---- round trip and writing ---------------------------------------------------

#[test]
fn round_trip_preserves_every_clip_and_the_manifest() {
    let root = scratch("round_trip");
    let dir = root.join("data");
    let all = write_dataset(&dir);
    let d = Dataset::open(&dir).unwrap();
    assert_eq!(d.len(), 11);
    assert_eq!(d.frames(), FRAMES);
    assert_eq!(d.dims(), FeatureDims::default());
    for (i, c) in all.iter().enumerate() {
        assert_eq!(&d.clip(i), c, "clip {i}");
    }
    let m = &d.manifest;
    assert_eq!((m.format.as_str(), m.version), ("latentact-dataset", 1));
    let ranges: Vec<_> = m
        .shards
        .iter()
        .map(|s| (s.first_clip, s.num_clips))
        .collect();
    assert_eq!(ranges, [(0, 4), (4, 4), (8, 3)]);
    assert_eq!(m.taxonomy, taxonomy());
    assert_eq!(m.metadata["generator"], "tests/dataset.rs");
    assert_eq!(m.splits, make_splits(d.labels(), 3));
    // The shard holds exactly the documented tensors, contacts as U8.
    let bytes = std::fs::read(dir.join(&m.shards[2].file)).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let names: BTreeSet<&str> = st.names().into_iter().collect();
    let want: BTreeSet<&str> = latentact::data::dataset::TENSORS.into_iter().collect();
    assert_eq!(names, want);
    let contacts = st.tensor("contacts").unwrap();
    assert_eq!(contacts.dtype(), Dtype::U8);
    assert_eq!(contacts.shape(), [3, FRAMES, 778]);
    assert_eq!(st.tensor("task_id").unwrap().dtype(), Dtype::U32);
    // The manifest is plain JSON that names things.
    let text = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
    assert_mentions(
        &text,
        &["\"kitchen\"", "\"shard-00001.safetensors\"", "\"object\""],
    );
}

#[test]
fn writer_is_atomic_and_cleans_up() {
    let root = scratch("atomic");
    let out = root.join("data");
    let all = clips(5);
    let mut w = DatasetWriter::create(&out, spec(2)).unwrap();
    for c in &all {
        w.add(c).unwrap();
    }
    // Two shards are written, but nothing is visible under the real name.
    assert!(!out.exists());
    let temp: Vec<_> = std::fs::read_dir(&root).unwrap().collect();
    assert_eq!(temp.len(), 1, "one temporary directory");
    drop(w);
    assert_eq!(
        std::fs::read_dir(&root).unwrap().count(),
        0,
        "dropped writer left files"
    );

    write_dataset(&out);
    let e = DatasetWriter::create(&out, spec(2))
        .err()
        .unwrap()
        .to_string();
    assert_mentions(&e, &["already exists"]);
    // Replacing swaps in the new dataset and removes the old one.
    let mut w = DatasetWriter::create_replacing(&out, spec(2)).unwrap();
    for c in &all[..3] {
        w.add(c).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(Dataset::open(&out).unwrap().len(), 3);
    let left: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["data"], "only the dataset remains");
    // A directory that is not a dataset is never replaced.
    let other = root.join("not-a-dataset");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("keep.txt"), "x").unwrap();
    let e = DatasetWriter::create_replacing(&other, spec(2))
        .err()
        .unwrap()
        .to_string();
    assert_mentions(&e, &["not a latentact dataset"]);
    assert!(other.join("keep.txt").exists());
}

#[test]
fn writer_rejects_bad_clips_naming_field_and_clip() {
    let root = scratch("writer_rejects");
    let dir = root.join("data");
    let good = clips(3);
    let mut w = DatasetWriter::create(&dir, spec(8)).unwrap();
    w.add(&good[0]).unwrap();
    w.add(&good[1]).unwrap();
    let mut bad = good[2].clone();
    bad.trajectory.pop();
    let e = w.add(&bad).unwrap_err().to_string();
    assert_mentions(&e, &["trajectory", "clip 2", "279 values", "280"]);
    let mut bad = good[2].clone();
    bad.contact_points[5] = f32::NAN;
    let e = w.add(&bad).unwrap_err().to_string();
    assert_mentions(&e, &["contact_points", "clip 2", "NaN", "frame 1, index 2"]);
    let mut bad = good[2].clone();
    bad.contacts[778 + 9] = 2;
    let e = w.add(&bad).unwrap_err().to_string();
    assert_mentions(&e, &["contacts", "clip 2", "value 2", "frame 1, index 9"]);
    let mut bad = good[2].clone();
    bad.labels.scene = 2;
    let e = w.add(&bad).unwrap_err().to_string();
    assert_mentions(&e, &["scene_id", "clip 2", "scene id 2", "2 scenes"]);
    let mut bad = good[2].clone();
    bad.labels.object = (bad.labels.object + 1) % 6;
    let e = w.add(&bad).unwrap_err().to_string();
    assert_mentions(&e, &["task_id", "clip 2"]);
    // Rejected clips were not queued.
    assert_eq!(w.len(), 2);
    w.add(&good[2]).unwrap();
    w.finish().unwrap();
    assert_eq!(Dataset::open(&dir).unwrap().len(), 3);
}

// ---- reader rejections --------------------------------------------------------

#[test]
fn reader_rejects_a_missing_tensor() {
    let root = scratch("missing");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 1, |b| {
        b.remove("goal_features_nohand");
    });
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &[
            "shard-00001.safetensors",
            "\"goal_features_nohand\"",
            "missing",
        ],
    );
}

#[test]
fn reader_rejects_a_wrong_shape() {
    let root = scratch("shape");
    let dir = root.join("data");
    write_dataset(&dir);
    // 69 trajectory dims instead of 70 (same byte count as 4 × 4 × 69 floats).
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("trajectory").unwrap();
        t.1 = vec![4, FRAMES, 69];
        t.2.truncate(4 * FRAMES * 69 * 4);
    });
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &[
            "shard-00000.safetensors",
            "\"trajectory\"",
            "[4, 4, 69]",
            "[4, 4, 70]",
        ],
    );
    // A shard holding fewer clips than the manifest says.
    let root = scratch("shape_clips");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 2, |b| {
        let t = b.get_mut("text_features").unwrap();
        t.1 = vec![2, 512];
        t.2.truncate(2 * 512 * 4);
    });
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &["shard-00002", "\"text_features\"", "[2, 512]", "[3, 512]"],
    );
}

#[test]
fn reader_rejects_a_wrong_dtype() {
    let root = scratch("dtype");
    let dir = root.join("data");
    write_dataset(&dir);
    // Contacts stored as f32 0/1 instead of u8.
    rewrite_shard(&dir, 1, |b| {
        let t = b.get_mut("contacts").unwrap();
        let floats: Vec<f32> = t.2.iter().map(|&v| v as f32).collect();
        *t = (Dtype::F32, t.1.clone(), f32_bytes(&floats));
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["shard-00001", "\"contacts\"", "F32", "U8"]);
    // Features as f64.
    let root = scratch("dtype_f64");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("image_features").unwrap();
        let wide: Vec<u8> =
            t.2.chunks(4)
                .flat_map(|c| (f32::from_le_bytes(c.try_into().unwrap()) as f64).to_le_bytes())
                .collect();
        *t = (Dtype::F64, t.1.clone(), wide);
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["\"image_features\"", "F64", "F32"]);
}

#[test]
fn reader_rejects_nan_and_inf_naming_the_clip() {
    for (bad, tensor, index, want) in [
        (
            f32::NAN,
            "trajectory",
            70 * FRAMES + 70 * 2 + 5,
            "frame 2, index 5",
        ),
        (f32::INFINITY, "goal_features", 768 * 2 + 100, "index 100"),
        (
            f32::NEG_INFINITY,
            "contact_points",
            3 * FRAMES * 2 + 3 + 1,
            "frame 1, index 1",
        ),
    ] {
        let root = scratch(&format!("nonfinite_{tensor}"));
        let dir = root.join("data");
        write_dataset(&dir);
        // Shard 1 starts at dataset clip 4: the bad value is in shard clip 1
        // (trajectory) or 2, i.e. dataset clip 5 or 6.
        rewrite_shard(&dir, 1, |b| {
            let t = b.get_mut(tensor).unwrap();
            t.2[4 * index..4 * index + 4].copy_from_slice(&bad.to_le_bytes());
        });
        let e = open_err(&dir);
        let clip = if tensor == "trajectory" {
            "clip 5"
        } else {
            "clip 6"
        };
        assert_mentions(
            &e,
            &[
                "shard-00001",
                &format!("\"{tensor}\""),
                clip,
                &bad.to_string(),
                want,
            ],
        );
    }
}

#[test]
fn reader_rejects_ids_out_of_range() {
    let root = scratch("ids");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 2, |b| {
        let t = b.get_mut("action_id").unwrap();
        t.2[4..8].copy_from_slice(&5u32.to_le_bytes());
    });
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &[
            "shard-00002",
            "\"action_id\"",
            "clip 9",
            "action id 5",
            "5 actions",
        ],
    );

    // A valid task id whose (object, action) is not the clip's.
    let root = scratch("ids_task");
    let dir = root.join("data");
    let all = write_dataset(&dir);
    let other = (all[1].labels.task + 1) % 20;
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("task_id").unwrap();
        t.2[4..8].copy_from_slice(&other.to_le_bytes());
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["\"task_id\"", "clip 1", "but the clip has"]);

    // I32 labels are accepted, but not negative ones.
    let root = scratch("ids_i32");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("scene_id").unwrap();
        t.0 = Dtype::I32;
    });
    Dataset::open(&dir).expect("non-negative I32 labels are fine");
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("scene_id").unwrap();
        t.2[12..16].copy_from_slice(&(-3i32).to_le_bytes());
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["\"scene_id\"", "clip 3", "negative id -3"]);
}

#[test]
fn reader_rejects_contacts_and_flags_other_than_0_1() {
    let root = scratch("binary");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 0, |b| {
        let t = b.get_mut("contacts").unwrap();
        t.2[778 * FRAMES * 3 + 778 + 12] = 255;
    });
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &["\"contacts\"", "clip 3", "value 255", "frame 1, index 12"],
    );

    let root = scratch("binary_hand");
    let dir = root.join("data");
    write_dataset(&dir);
    rewrite_shard(&dir, 1, |b| {
        b.get_mut("hand_visible").unwrap().2[0] = 7;
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["\"hand_visible\"", "clip 4", "value 7"]);
}

#[test]
fn reader_rejects_a_truncated_shard() {
    let root = scratch("truncated");
    let dir = root.join("data");
    write_dataset(&dir);
    let m = Manifest::read(&dir).unwrap();
    let path = dir.join(&m.shards[1].file);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 1000]).unwrap();
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &[
            "shard-00001.safetensors",
            "truncated",
            &bytes.len().to_string(),
        ],
    );
    // Even when the manifest agrees with the short file, parsing catches it.
    let mut m = m;
    reseal(&dir, &mut m, 1, &bytes[..bytes.len() - 1000]);
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &["shard-00001.safetensors", "not a valid safetensors file"],
    );
    // A missing shard.
    std::fs::remove_file(&path).unwrap();
    let e = open_err(&dir);
    assert_mentions(&e, &["shard-00001.safetensors"]);
}

#[test]
fn reader_rejects_a_corrupt_shard_by_checksum() {
    let root = scratch("checksum");
    let dir = root.join("data");
    write_dataset(&dir);
    let m = Manifest::read(&dir).unwrap();
    let path = dir.join(&m.shards[0].file);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let e = open_err(&dir);
    assert_mentions(
        &e,
        &["shard-00000.safetensors", "checksum", &m.shards[0].fnv1a64],
    );
}

#[test]
fn reader_rejects_manifests_inconsistent_with_themselves_or_the_shards() {
    #[allow(clippy::type_complexity)]
    let edits: Vec<(&str, Box<dyn Fn(&mut Manifest)>, &[&str])> = vec![
        (
            "gap",
            Box::new(|m| m.shards[1].first_clip = 5),
            &["shard 1", "starts at clip 5, expected 4"],
        ),
        (
            "count",
            Box::new(|m| m.num_clips = 12),
            &["hold 11 clips", "num_clips says 12"],
        ),
        (
            "shard_clips",
            Box::new(|m| {
                m.shards[2].num_clips = 4;
                m.num_clips = 12;
            }),
            &["shard-00002", "[3, 4, 70]", "[4, 4, 70]"],
        ),
        (
            "path",
            Box::new(|m| m.shards[0].file = "../elsewhere.safetensors".into()),
            &["plain file name"],
        ),
        (
            "version",
            Box::new(|m| m.version = 99),
            &["version 99 is not supported"],
        ),
        (
            "split_range",
            Box::new(|m| {
                m.splits
                    .kinds
                    .get_mut(&SplitKind::Object)
                    .unwrap()
                    .test
                    .push(40)
            }),
            &["split \"object\" test", "clip 40 is out of range"],
        ),
        (
            "split_overlap",
            Box::new(|m| {
                // Move a train clip whose object other train clips share.
                let labels: Vec<ClipLabels> = clips(11).iter().map(|c| c.labels).collect();
                let s = m.splits.kinds.get_mut(&SplitKind::Object).unwrap();
                let object = |c: &u32| labels[*c as usize].object;
                let k = (0..s.train.len())
                    .find(|&k| {
                        s.train
                            .iter()
                            .filter(|c| object(c) == object(&s.train[k]))
                            .count()
                            > 1
                    })
                    .expect("two train clips with one object");
                let c = s.train.remove(k);
                s.test.push(c);
                s.test.sort();
            }),
            &["split \"object\"", "is in train", "and in test"],
        ),
        (
            "taxonomy",
            Box::new(|m| {
                let t = m.taxonomy.tasks[0];
                m.taxonomy.tasks.push(t)
            }),
            &["tasks[20]", "listed twice"],
        ),
    ];
    for (name, edit, want) in edits {
        let root = scratch(&format!("manifest_{name}"));
        let dir = root.join("data");
        write_dataset(&dir);
        let mut m = Manifest::read(&dir).unwrap();
        edit(&mut m);
        m.write(&dir).unwrap();
        let e = open_err(&dir);
        assert_mentions(&e, want);
        if name != "shard_clips" {
            assert_mentions(&e, &["manifest.json"]);
        }
    }
    let dir = scratch("manifest_missing");
    let e = open_err(&dir);
    assert_mentions(&e, &["manifest.json", "is", "a latentact dataset"]);
}

// ---- splits -------------------------------------------------------------------

/// Labels shaped like the synthetic world: 24 actions, 120 objects, tasks
/// the (object, action) pairs used, 2 scenes (60:40).
fn world_labels(n: usize) -> Vec<ClipLabels> {
    let r = values(3 * n, 77);
    let mut tasks: BTreeMap<(u32, u32), u32> = BTreeMap::new();
    (0..n)
        .map(|i| {
            let object = (((r[3 * i] + 1.0) * 60.0) as u32).min(119);
            let action = (((r[3 * i + 1] + 1.0) * 12.0) as u32).min(23);
            let next = tasks.len() as u32;
            let task = *tasks.entry((object, action)).or_insert(next);
            let scene = (r[3 * i + 2] > 0.2) as u32;
            ClipLabels {
                action,
                object,
                task,
                scene,
            }
        })
        .collect()
}

#[test]
fn splits_are_disjoint_by_the_held_out_attribute_and_near_80_10_10() {
    let labels = world_labels(3000);
    let splits = make_splits(&labels, 11);
    // The splits are checked against the labels like the reader does.
    let mut tax = Taxonomy {
        actions: (0..24).map(|i| format!("a{i}")).collect(),
        objects: (0..120).map(|i| format!("o{i}")).collect(),
        ..Default::default()
    };
    let mut tasks: Vec<(u32, Task)> = labels
        .iter()
        .map(|l| {
            (
                l.task,
                Task {
                    object: l.object,
                    action: l.action,
                },
            )
        })
        .collect();
    tasks.sort();
    tasks.dedup();
    tax.tasks = tasks.into_iter().map(|(_, t)| t).collect();
    tax.scenes = vec!["s0".into(), "s1".into()];
    splits.validate_against(&labels, &tax).unwrap();

    // (kind, tolerance on the val and test fractions)
    for (kind, tol) in [
        (SplitKind::Task, 0.01),
        (SplitKind::Object, 0.01),
        (SplitKind::Action, 0.03),
    ] {
        let s = splits.get(kind).unwrap();
        let all: BTreeSet<u32> = s
            .train
            .iter()
            .chain(&s.val)
            .chain(&s.test)
            .copied()
            .collect();
        assert_eq!(all.len(), labels.len(), "{kind:?}: every clip exactly once");
        assert_eq!(s.train.len() + s.val.len() + s.test.len(), labels.len());
        let values = |clips: &[u32]| -> BTreeSet<u32> {
            clips
                .iter()
                .map(|&c| kind.attribute(&labels[c as usize]))
                .collect()
        };
        let (tr, va, te) = (values(&s.train), values(&s.val), values(&s.test));
        assert!(
            tr.is_disjoint(&va) && tr.is_disjoint(&te) && va.is_disjoint(&te),
            "{kind:?}"
        );
        assert_eq!(va, s.val_values.iter().copied().collect());
        assert_eq!(te, s.test_values.iter().copied().collect());
        assert!(!s.val_test_share_values);
        let n = labels.len() as f64;
        for (part, len) in [("val", s.val.len()), ("test", s.test.len())] {
            let f = len as f64 / n;
            assert!(
                (f - 0.1).abs() <= tol,
                "{kind:?} {part}: {f:.3} of the clips"
            );
        }
    }
    // Two scenes: one held out, its clips split between val and test.
    let s = splits.get(SplitKind::Scene).unwrap();
    assert!(s.val_test_share_values);
    assert_eq!(s.val_values, s.test_values);
    let held = s.test_values[0];
    assert!(s.train.iter().all(|&c| labels[c as usize].scene != held));
    assert!(s
        .val
        .iter()
        .chain(&s.test)
        .all(|&c| labels[c as usize].scene == held));
    assert!(s.val.len().abs_diff(s.test.len()) <= 1);

    // Deterministic in the seed.
    assert_eq!(make_splits(&labels, 11), splits);
    let other = make_splits(&labels, 12);
    assert_ne!(
        other.get(SplitKind::Object).unwrap().test_values,
        splits.get(SplitKind::Object).unwrap().test_values
    );
}

#[test]
fn splits_need_two_values_and_few_groups_still_fill_every_part() {
    // One scene: no scene split, and asking for it says why.
    let mut labels = world_labels(200);
    for l in &mut labels {
        l.scene = 0;
    }
    let splits = make_splits(&labels, 1);
    assert!(splits.kinds.contains_key(&SplitKind::Object));
    let e = splits.get(SplitKind::Scene).unwrap_err().to_string();
    assert_mentions(&e, &["no scene split", "at least two values"]);
    // Three actions, one of them 90% of the clips: each part gets a group.
    let labels: Vec<ClipLabels> = (0..100)
        .map(|i| ClipLabels {
            action: if i < 90 { 0 } else { 1 + (i % 2) as u32 },
            ..Default::default()
        })
        .collect();
    let s = make_splits(&labels, 5);
    let a = s.get(SplitKind::Action).unwrap();
    assert!(!a.train.is_empty() && !a.val.is_empty() && !a.test.is_empty());
    assert_eq!(a.train.len() + a.val.len() + a.test.len(), 100);
}

// ---- batching -----------------------------------------------------------------

#[test]
fn batches_cover_a_split_once_in_a_seeded_order() {
    let root = scratch("batches");
    let dir = root.join("data");
    let all = write_dataset(&dir);
    let d = Dataset::open(&dir).unwrap();
    let clips: Vec<u32> = (0..11).collect();
    let order = |seed: Option<u64>, drop_last: bool| -> Vec<Vec<u32>> {
        d.batches(&clips, 3, seed, drop_last)
            .map(|b| b.clips)
            .collect()
    };
    let a = order(Some(1), false);
    assert_eq!(a.iter().map(|b| b.len()).collect::<Vec<_>>(), [3, 3, 3, 2]);
    let mut seen: Vec<u32> = a.concat();
    assert_ne!(seen, clips, "shuffled");
    seen.sort();
    assert_eq!(seen, clips, "every clip once");
    assert_eq!(order(Some(1), false), a, "same seed, same order");
    assert_ne!(order(Some(2), false), a, "another seed, another order");
    assert_eq!(
        order(None, false).concat(),
        clips,
        "no seed keeps the order"
    );
    let dropped = order(Some(1), true);
    assert_eq!(dropped, a[..3].to_vec());
    assert_eq!(d.batches(&clips, 3, Some(1), true).num_batches(), 3);
    assert_eq!(d.batches(&clips, 3, Some(1), false).num_batches(), 4);

    // Contents: clip k of the batch is dataset clip clips[k], contacts as f32.
    let b = d.batch(&[7, 2]);
    assert_eq!(b.len(), 2);
    assert_eq!(b.trajectory_shape(), [2, FRAMES, 70]);
    assert_eq!(b.contacts_shape(), [2, FRAMES, 778]);
    assert_eq!(b.contact_points_shape(), [2, FRAMES, 3]);
    assert_eq!(b.image_shape(), [2, 768]);
    assert_eq!(b.text_shape(), [2, 512]);
    let (t, v) = (FRAMES * 70, FRAMES * 778);
    assert_eq!(b.trajectory[..t], all[7].trajectory[..]);
    assert_eq!(b.trajectory[t..], all[2].trajectory[..]);
    let contacts: Vec<f32> = all[2].contacts.iter().map(|&c| c as f32).collect();
    assert_eq!(b.contacts[v..], contacts[..]);
    assert_eq!(
        b.goal_features_nohand[768..],
        all[2].goal_features_nohand[..]
    );
    assert_eq!(b.text_features[..512], all[7].text_features[..]);
    assert_eq!(b.labels, [all[7].labels, all[2].labels]);
    assert_eq!(b.hand_visible, [false, true]);

    // Over a real split.
    let split = d.split(SplitKind::Object).unwrap();
    let seen: BTreeSet<u32> = d
        .batches(&split.train, 2, Some(9), false)
        .flat_map(|b| b.clips)
        .collect();
    assert_eq!(seen, split.train.iter().copied().collect());
}

/// Write and read speed at the SPEC's sizes (512 clips × 30 frames, shards
/// of 256): `cargo test --release --test dataset -- --ignored --nocapture`.
#[test]
#[ignore]
fn time_write_and_open_512_clips() {
    use std::time::Instant;
    let root = scratch("timing");
    let dir = root.join("data");
    let tax = taxonomy();
    let all: Vec<Clip> = (0..512)
        .map(|i| clip(i, 30, FeatureDims::default(), &tax))
        .collect();
    let t = Instant::now();
    let mut spec = DatasetSpec::new(30, tax);
    spec.shard_size = 256;
    let mut w = DatasetWriter::create(&dir, spec).unwrap();
    for c in &all {
        w.add(c).unwrap();
    }
    let m = w.finish().unwrap();
    let write_s = t.elapsed().as_secs_f64();
    let bytes: u64 = m.shards.iter().map(|s| s.bytes).sum();
    let t = Instant::now();
    let d = Dataset::open(&dir).unwrap();
    let open_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let n: usize = d
        .batches(&(0..512).collect::<Vec<_>>(), 32, Some(1), false)
        .map(|b| b.len())
        .sum();
    let batch_s = t.elapsed().as_secs_f64();
    println!(
        "512 clips, {:.1} MB: write {:.0} ms, open+validate {:.0} ms ({:.0} MB/s), 16 batches of 32: {:.0} ms ({n} clips)",
        bytes as f64 / 1e6,
        write_s * 1e3,
        open_s * 1e3,
        bytes as f64 / 1e6 / open_s,
        batch_s * 1e3
    );
}

// ---- a batch as one file (what the browser build loads) ------------------------

#[test]
fn a_clip_batch_round_trips_through_one_safetensors_file() {
    let root = scratch("batch_file");
    let dir = root.join("data");
    write_dataset(&dir);
    let d = Dataset::open(&dir).unwrap();
    let batch = d.batch(&[7, 2, 9]);
    let bytes = batch.to_safetensors().unwrap();
    let back = latentact::data::ClipBatch::from_safetensors(&bytes, "batch.safetensors").unwrap();
    assert_eq!(back, batch);

    // A missing or misshapen tensor is named, with the file.
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let rewrite = |skip: &str, replace: Option<(&str, Vec<usize>)>| -> Vec<u8> {
        let mut views = Vec::new();
        let mut owned = Vec::new();
        for (name, view) in st.tensors() {
            if name == skip {
                if let Some((n, shape)) = &replace {
                    let numel: usize = shape.iter().product();
                    owned.push((n.to_string(), shape.clone(), vec![0u8; numel * 4]));
                }
                continue;
            }
            views.push((name, view));
        }
        let mut all: Vec<(String, safetensors::tensor::TensorView)> = views;
        for (n, shape, data) in &owned {
            all.push((
                n.clone(),
                safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), data).unwrap(),
            ));
        }
        safetensors::serialize(all, None).unwrap()
    };
    let err = latentact::data::ClipBatch::from_safetensors(&rewrite("text_features", None), "b.st")
        .unwrap_err()
        .to_string();
    assert_mentions(&err, &["b.st", "text_features"]);
    let err = latentact::data::ClipBatch::from_safetensors(
        &rewrite("contacts", Some(("contacts", vec![3, FRAMES + 1, 778]))),
        "b.st",
    )
    .unwrap_err()
    .to_string();
    assert_mentions(&err, &["b.st", "\"contacts\"", &format!("{}", FRAMES + 1)]);
}

// ---- per-frame image features (optional) ----------------------------------------

/// `clips(n)` with `frame_features` [T, image] each.
fn clips_with_frames(n: usize) -> Vec<Clip> {
    let d = FeatureDims::default();
    clips(n)
        .into_iter()
        .enumerate()
        .map(|(i, mut c)| {
            c.frame_features = values(FRAMES * d.image, 900 + i as u64);
            c
        })
        .collect()
}

#[test]
fn frame_features_round_trip_and_are_checked() {
    let root = scratch("frame_features");
    let dir = root.join("data");
    let all = clips_with_frames(7);
    let mut s = spec(4);
    s.frame_features = true;
    let mut w = DatasetWriter::create(&dir, s.clone()).unwrap();
    for c in &all {
        w.add(c).unwrap();
    }
    w.finish().unwrap();
    let d = Dataset::open(&dir).unwrap();
    assert!(d.manifest.frame_features);
    for (i, c) in all.iter().enumerate() {
        assert_eq!(&d.clip(i), c, "clip {i}");
    }
    // A batch gathers them in batch order, and they survive the batch file.
    let batch = d.batch(&[5, 1]);
    let w768 = FRAMES * 768;
    assert_eq!(&batch.frame_features[..w768], &all[5].frame_features[..]);
    assert_eq!(&batch.frame_features[w768..], &all[1].frame_features[..]);
    let bytes = batch.to_safetensors().unwrap();
    let back = latentact::data::ClipBatch::from_safetensors(&bytes, "b.st").unwrap();
    assert_eq!(back, batch);

    // A dataset without them has an empty column, and its manifest omits
    // the field (older readers see the same JSON as before).
    let plain = root.join("plain");
    let mut w = DatasetWriter::create(&plain, spec(4)).unwrap();
    for c in clips(3) {
        w.add(&c).unwrap();
    }
    w.finish().unwrap();
    let p = Dataset::open(&plain).unwrap();
    assert!(p.batch(&[0, 2]).frame_features.is_empty());
    let text = std::fs::read_to_string(plain.join("manifest.json")).unwrap();
    assert!(!text.contains("frame_features"), "{text}");

    // The writer refuses a clip of the wrong length either way, naming it.
    let mut w = DatasetWriter::create(&root.join("bad"), s).unwrap();
    let mut short = all[0].clone();
    short.frame_features.pop();
    let e = format!("{:#}", w.add(&short).unwrap_err());
    assert_mentions(
        &e,
        &["frame_features", "clip 0", &format!("{}", FRAMES * 768)],
    );
    let mut w = DatasetWriter::create(&root.join("bad2"), spec(4)).unwrap();
    let e = format!("{:#}", w.add(&all[0]).unwrap_err());
    assert_mentions(&e, &["frame_features", "no per-frame features"]);
    let mut nan = all[1].clone();
    nan.frame_features[768 + 5] = f32::NAN;
    let mut s = spec(4);
    s.frame_features = true;
    let mut w = DatasetWriter::create(&root.join("bad3"), s).unwrap();
    let e = format!("{:#}", w.add(&nan).unwrap_err());
    assert_mentions(&e, &["frame_features", "NaN", "frame 1"]);

    // A manifest that promises them with a shard that lacks them is named.
    rewrite_shard(&dir, 1, |b| {
        b.remove("frame_features");
    });
    let e = open_err(&dir);
    assert_mentions(&e, &["shard-00001.safetensors", "\"frame_features\""]);
}
