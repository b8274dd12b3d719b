//! The synthetic world (SPEC §5): taxonomy sizes, determinism by seed,
//! the written dataset validates, trajectories and labels are sane, and the
//! `data synth` / `data inspect` commands work end to end.

mod common;

use std::process::Command;

use latentact::data::{Dataset, SplitKind};
use latentact::mano::procedural::right_hand;
use latentact::model::trajectory;
use latentact::synth::features::text_features;
use latentact::synth::{synthesize, taxonomy, HiddenDraws, SynthConfig, WorldSimulator};

const T: usize = 8;

#[test]
fn taxonomy_has_the_spec_sizes_and_validates() {
    let tax = taxonomy::taxonomy();
    assert_eq!(tax.actions.len(), 24);
    assert_eq!(tax.objects.len(), 120);
    assert_eq!(tax.scenes.len(), 2);
    assert!(
        (760..=840).contains(&tax.tasks.len()),
        "{} tasks, expected about 800",
        tax.tasks.len()
    );
    tax.validate().unwrap();
    // Every action and every object takes part in some task.
    for a in 0..24 {
        assert!(
            tax.tasks.iter().any(|t| t.action == a),
            "action {a} has no task"
        );
    }
    for o in 0..120 {
        assert!(
            tax.tasks.iter().any(|t| t.object == o),
            "object {o} has no task"
        );
    }
    assert_eq!(taxonomy::tasks(), tax.tasks, "tasks are fixed");
}

#[test]
fn text_features_are_unit_and_share_words() {
    let a = text_features("open the water bottle").unwrap();
    let b = text_features("close the water bottle").unwrap();
    let c = text_features("tap the stove knob").unwrap();
    let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>();
    assert_eq!(a.len(), 512);
    assert!((dot(&a, &a) - 1.0).abs() < 1e-5);
    assert!(dot(&a, &b) > 0.5, "3 of 4 words shared: {}", dot(&a, &b));
    assert!(dot(&a, &c) < dot(&a, &b));
    assert!(text_features("  ").is_err());
}

#[test]
fn clips_are_deterministic_and_sane() {
    let ctx = common::ctx();
    let sim = WorldSimulator::new(&ctx, &right_hand(), T).unwrap();
    let a = sim.simulate(7, 3).unwrap();
    let b = sim.simulate(7, 3).unwrap();
    assert_eq!(a.clip, b.clip, "same (seed, index) gives the same clip");
    let other = sim.simulate(8, 3).unwrap();
    assert_ne!(a.clip.trajectory, other.clip.trajectory, "the seed matters");

    let mut first_contact = 0;
    let n = 6;
    for i in 0..n {
        let s = sim.simulate(1, i).unwrap();
        let c = &s.clip;
        assert!(c.trajectory.iter().all(|v| v.is_finite()));
        for t in 0..T {
            let row = &c.trajectory[t * trajectory::DIM..(t + 1) * trajectory::DIM];
            let trans = &row[trajectory::HAND_TRANS];
            // The hand is in front of the first camera, within a metre.
            assert!(
                trans.iter().all(|v| v.abs() < 1.0) && trans[2] > 0.1,
                "clip {i} frame {t}: hand translation {trans:?}"
            );
            assert!(row[trajectory::POSE].iter().all(|v| v.abs() < 4.0));
            if t == 0 {
                assert_eq!(
                    &row[trajectory::CAMERA_ROT6D],
                    &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                    "frame 0 camera is the reference"
                );
                assert_eq!(&row[trajectory::CAMERA_TRANS], &[0.0, 0.0, 0.0]);
            } else {
                assert!(row[trajectory::CAMERA_TRANS].iter().all(|v| v.abs() < 0.2));
            }
            // Contact points: the centroid of the contact vertices, near the hand.
            let contact: Vec<usize> = (0..778).filter(|&v| c.contacts[t * 778 + v] != 0).collect();
            let p = &c.contact_points[t * 3..t * 3 + 3];
            if contact.is_empty() {
                assert_eq!(p, &[0.0, 0.0, 0.0]);
            } else {
                let nearest = (0..778)
                    .map(|v| {
                        let q = &s.vertices[(t * 778 + v) * 3..][..3];
                        (0..3).map(|k| (q[k] - p[k]).powi(2)).sum::<f32>().sqrt()
                    })
                    .fold(f32::INFINITY, f32::min);
                assert!(
                    nearest < 0.05,
                    "clip {i} frame {t}: contact point {nearest} m from the hand"
                );
                if t == 0 {
                    first_contact += 1;
                    assert!(
                        (5..=400).contains(&contact.len()),
                        "clip {i}: {} contact vertices in frame 0",
                        contact.len()
                    );
                }
            }
        }
        assert_ne!(
            c.image_features, c.image_features_nohand,
            "clip {i}: hand removed"
        );
        assert_ne!(c.image_features, c.goal_features, "clip {i}: goal differs");
        assert!(c.hand_visible, "clip {i}: the hand is in view at the start");
        assert_eq!(c.text_features, text_features(&s.text).unwrap());
    }
    assert!(
        first_contact >= n - 1,
        "{first_contact} of {n} first frames in contact"
    );
}

/// The diagnostic re-simulation (`examples/observable_floor.rs`) changes what
/// no input shows and keeps what the inputs show: the task, the text and the
/// hand-removed first image.
#[test]
fn hidden_draws_change_only_what_no_input_shows() {
    let ctx = common::ctx();
    let mut sim = WorldSimulator::new(&ctx, &right_hand(), T).unwrap();
    let drawn = sim.simulate(5, 2).unwrap();
    sim.hidden = HiddenDraws::AtMean;
    let at_mean = sim.simulate(5, 2).unwrap();
    sim.hidden = HiddenDraws::Redrawn(1);
    let redrawn = sim.simulate(5, 2).unwrap();
    assert_eq!(
        sim.simulate(5, 2).unwrap().clip,
        redrawn.clip,
        "redraws repeat"
    );
    sim.hidden = HiddenDraws::Redrawn(2);
    let other = sim.simulate(5, 2).unwrap();
    for (name, s) in [
        ("at mean", &at_mean),
        ("redrawn", &redrawn),
        ("other", &other),
    ] {
        assert_eq!(s.text, drawn.text, "{name}: text");
        assert_eq!(s.clip.labels, drawn.clip.labels, "{name}: labels");
        assert_eq!(
            s.clip.image_features_nohand, drawn.clip.image_features_nohand,
            "{name}: the first image without the hand"
        );
        assert_ne!(
            s.clip.trajectory, drawn.clip.trajectory,
            "{name}: trajectory"
        );
    }
    assert_ne!(redrawn.clip.trajectory, other.clip.trajectory);
    for t in 0..T {
        let row = &at_mean.clip.trajectory[t * trajectory::DIM..(t + 1) * trajectory::DIM];
        assert!(
            row[trajectory::BETAS].iter().all(|&b| b == 0.0),
            "betas at their mean"
        );
    }
}

#[test]
fn synthesised_dataset_opens_validates_and_repeats() {
    let ctx = common::ctx();
    let dir = std::env::temp_dir().join(format!("latentact-synth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = SynthConfig {
        clips: 6,
        frames: T,
        seed: 5,
        shard_size: 4,
        replace: false,
        world: latentact::synth::World::V1,
        frame_features: false,
    };
    let mut seen = Vec::new();
    let (manifest, stats) = synthesize(&ctx, &right_hand(), &config, &dir.join("a"), &mut |d| {
        seen.push(d)
    })
    .unwrap();
    assert_eq!(seen, (1..=6).collect::<Vec<_>>());
    assert_eq!(manifest.num_clips, 6);
    assert_eq!(manifest.shards.len(), 2);
    assert_eq!(stats.clips, 6);
    let ds = Dataset::open(&dir.join("a")).unwrap();
    assert_eq!(ds.len(), 6);
    assert_eq!(ds.frames(), T);
    for kind in SplitKind::ALL {
        let s = ds.split(kind).unwrap();
        assert_eq!(s.train.len() + s.val.len() + s.test.len(), 6);
    }
    // Clips of the same task have the same text features.
    for i in 0..6 {
        for j in 0..6 {
            let (a, b) = (ds.clip(i), ds.clip(j));
            if a.labels.task == b.labels.task {
                assert_eq!(a.text_features, b.text_features);
            }
        }
    }
    // Same seed, same clips, and the same bytes: shard headers are written
    // with sorted keys, so the files and their checksums repeat too.
    synthesize(&ctx, &right_hand(), &config, &dir.join("b"), &mut |_| {}).unwrap();
    let again = Dataset::open(&dir.join("b")).unwrap();
    for i in 0..6 {
        assert!(
            ds.clip(i) == again.clip(i),
            "clip {i} differs between two runs with one seed"
        );
    }
    assert_eq!(ds.manifest.splits, again.manifest.splits);
    assert_eq!(ds.manifest.shards, again.manifest.shards);
    for shard in &ds.manifest.shards {
        let a = std::fs::read(dir.join("a").join(&shard.file)).unwrap();
        let b = std::fs::read(dir.join("b").join(&shard.file)).unwrap();
        assert!(a == b, "{} differs byte-wise between two runs", shard.file);
    }
    // An existing dataset is not overwritten without `replace`.
    let err = synthesize(&ctx, &right_hand(), &config, &dir.join("a"), &mut |_| {}).unwrap_err();
    assert!(format!("{err:#}").contains(&dir.join("a").display().to_string()));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_synth_and_inspect() {
    let dir = std::env::temp_dir().join(format!("latentact-synth-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args([
            "data", "synth", "--clips", "6", "--frames", "8", "--seed", "2", "--out",
        ])
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("wrote 6 clips of 8 frames"), "{stdout}");
    assert!(stdout.contains("object"), "{stdout}");
    let pngs = dir.join("png");
    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(["data", "inspect", "--render", "2", "--png-out"])
        .arg(&pngs)
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("6 clips of 8 frames, 24 actions, 120 objects"),
        "{stdout}"
    );
    assert!(stdout.contains("clips per action"), "{stdout}");
    for k in 0..2 {
        let png = std::fs::read(pngs.join(format!("clip-000{k}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
    // A missing dataset is named in the error.
    let missing = dir.join("nothing-here");
    let out = Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(["data", "inspect"])
        .arg(&missing)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing-here"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `frame_features`: every frame's hand-visible render, of which the first
/// and last are the clip's image and goal features; the frames between show
/// the hand moving, and nothing else about the clip changes.
#[test]
fn frame_features_are_each_frames_hand_image() {
    let ctx = common::ctx();
    let mut sim =
        WorldSimulator::with_world(&ctx, &right_hand(), T, latentact::synth::World::V2).unwrap();
    let plain = sim.simulate(3, 4).unwrap().clip;
    assert!(plain.frame_features.is_empty());
    sim.frame_features = true;
    let mut with = sim.simulate(3, 4).unwrap().clip;
    let w = with.image_features.len();
    let f = std::mem::take(&mut with.frame_features);
    assert_eq!(f.len(), T * w);
    assert_eq!(&f[..w], &with.image_features[..], "frame 0 is the image");
    assert_eq!(
        &f[(T - 1) * w..],
        &with.goal_features[..],
        "the last is the goal"
    );
    for t in 1..T {
        assert_ne!(&f[t * w..(t + 1) * w], &f[(t - 1) * w..t * w], "frame {t}");
    }
    assert_eq!(with, plain, "the rest of the clip is the same");
}
