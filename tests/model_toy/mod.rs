//! A structured toy world for the model tests: each clip's trajectory and
//! contacts are a function of its action (the text features) and of one
//! number carried by its image features, so the conditioning predicts them.
#![allow(dead_code)]

use std::path::PathBuf;

use latentact::data::{
    Clip, ClipBatch, ClipLabels, Dataset, DatasetSpec, DatasetWriter, FeatureDims, Task, Taxonomy,
};

pub const ACTIONS: usize = 4;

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

pub fn taxonomy() -> Taxonomy {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let tasks = (0..ACTIONS as u32)
        .flat_map(|a| {
            (0..2).map(move |o| Task {
                object: o,
                action: a,
            })
        })
        .collect();
    Taxonomy {
        actions: names(&["grab", "open", "pour", "press"]),
        objects: names(&["mug", "jar"]),
        tasks,
        scenes: names(&["kitchen", "office"]),
    }
}

/// Clip `i` of the toy world with `frames` frames.
pub fn clip(i: usize, frames: usize) -> Clip {
    let dims = FeatureDims::default();
    let action = i % ACTIONS;
    let object = (i / ACTIONS) % 2;
    // The image carries a scalar s in [-1, 1) in its first 8 features.
    let s = values(1, i as u64 + 11)[0];
    let mut image = values(dims.image, 1000 + action as u64);
    for v in image.iter_mut().take(8) {
        *v = s;
    }
    let mut nohand = image.clone();
    for v in nohand.iter_mut().skip(8).take(16) {
        *v = 0.0;
    }
    let base = values(dims.pose, 77 + action as u64);
    let mut trajectory = Vec::with_capacity(frames * dims.pose);
    let mut contacts = Vec::with_capacity(frames * dims.vertices);
    let mut points = Vec::with_capacity(frames * 3);
    for t in 0..frames {
        let phase = t as f32 / frames as f32;
        for (j, &b) in base.iter().enumerate() {
            trajectory.push(0.5 * b + 0.3 * s * phase + 0.1 * ((j + t) as f32 * 0.3).sin());
        }
        // Contact from frame 1 on (frame 0 has none), a band of vertices per action.
        let touching = t >= 1;
        for v in 0..dims.vertices {
            let band = (v + action * 150) % dims.vertices < 120;
            contacts.push((touching && band) as u8);
        }
        if touching {
            points.extend([
                0.05 * action as f32,
                0.02 * s + 0.01 * phase,
                0.4 + 0.01 * t as f32,
            ]);
        } else {
            points.extend([0.0, 0.0, 0.0]);
        }
    }
    let text = values(dims.text, 500 + action as u64);
    Clip {
        trajectory,
        contacts,
        contact_points: points,
        image_features: image.clone(),
        image_features_nohand: nohand.clone(),
        goal_features: image.iter().map(|v| v + 0.2 * s).collect(),
        goal_features_nohand: nohand.iter().map(|v| v + 0.2 * s).collect(),
        text_features: text,
        labels: ClipLabels {
            action: action as u32,
            object: object as u32,
            task: (action * 2 + object) as u32,
            scene: (i % 2) as u32,
        },
        hand_visible: true,
        frame_features: Vec::new(),
    }
}

/// A toy dataset of `n` clips written to a fresh directory.
pub fn dataset(name: &str, n: usize, frames: usize) -> Dataset {
    let dir: PathBuf = std::env::temp_dir()
        .join(format!("latentact-model-tests-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.parent().unwrap()).unwrap();
    let mut w = DatasetWriter::create(&dir, DatasetSpec::new(frames, taxonomy())).unwrap();
    for i in 0..n {
        w.add(&clip(i, frames)).unwrap();
    }
    w.finish().unwrap();
    Dataset::open(&dir).unwrap()
}

/// Saves a stage's store (parameters only, f32) as DIR/<stage>.safetensors.
pub fn save_stage(stage: &dyn latentact::model::Stage, dir: &std::path::Path) -> PathBuf {
    use latentact::checkpoint::{self, CheckpointInfo, Storage};
    let path = dir.join(format!("{}.safetensors", stage.name()));
    checkpoint::save(
        &path,
        &stage.params().tensors,
        None,
        &CheckpointInfo::default(),
        Storage::F32,
    )
    .unwrap();
    path
}

/// The first `n` clips as one batch.
pub fn batch(data: &Dataset, n: usize) -> ClipBatch {
    data.batch(&(0..n as u32).collect::<Vec<_>>())
}
