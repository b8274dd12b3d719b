//! World v2 of the synthetic world (issue 11 §2, docs/synthetic-world.md
//! "World v2"), checked on statistics of generated data: v1 is unchanged,
//! clips depend on (seed, index) only, every action is done with several
//! grasps and motions, the object shifts the grasp odds, the label noise has
//! its stated size, and the train means show structure to learn that one
//! mean per action no longer captures.

mod common;

use latentact::data::fnv1a64;
use latentact::eval::world_stats::{
    label_noise_size, mean_baselines, spread_tasks, BaselineConfig,
};
use latentact::mano::procedural::right_hand;
use latentact::synth::taxonomy::{self, OBJECTS};
use latentact::synth::v2::{self, grasp_probabilities, Timing};
use latentact::synth::{World, WorldSimulator};

/// FNV-1a of a clip's trajectory, contact points, two image features and
/// contacts, as little-endian bytes.
fn fingerprint(c: &latentact::data::Clip) -> u64 {
    let mut bytes: Vec<u8> = Vec::new();
    for v in c
        .trajectory
        .iter()
        .chain(&c.contact_points)
        .chain(&c.image_features)
        .chain(&c.goal_features_nohand)
    {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes.extend_from_slice(&c.contacts);
    fnv1a64(&bytes)
}

/// Fingerprints of clips 0..6 of seed 11 at T = 8 on CPU adapters. They were
/// the clips of the code before world v2 (commit 817b16e: `data synth --clips
/// 6 --frames 8 --seed 11` of that build and `--world v1` of a later one
/// wrote byte-identical shards) until 5c7199f changed the order in which
/// the skinning sums its pose blend (a matmul on CPU adapters). Then the
/// same command's shards differed from the build before it in 9 of 144
/// contact-point floats (by at most 7.5e-9 m) and 4 of 3360 trajectory
/// floats (at most 3e-8), and in nothing else: the contacts, features and
/// labels were identical. The fingerprints before 5c7199f were
/// 0xc1c30a9d1ea806fe, 0xaa4a2b2f2cbca600, 0x5ee783074a5e748c,
/// 0xa04eb6537f6fe9ec (clips 0-3; 4 and 5 are unchanged).
const V1_GOLDEN: [u64; 6] = [
    0x9e7e104bb571dcf6,
    0x028e8ee56984f478,
    0xd7c707171a733555,
    0xa3203594d5dc98c4,
    0x1daeaab4eb6af3b7,
    0x3776cfe04897495c,
];

#[test]
fn v1_clips_are_bit_for_bit_the_golden_ones() {
    let ctx = common::ctx();
    let sim = WorldSimulator::new(&ctx, &right_hand(), 8).unwrap();
    assert_eq!(sim.world, World::V1, "a plain simulator is v1");
    let now: Vec<u64> = (0..V1_GOLDEN.len() as u64)
        .map(|i| fingerprint(&sim.simulate(11, i).unwrap().clip))
        .collect();
    let hex: Vec<String> = now.iter().map(|f| format!("0x{f:016x}")).collect();
    assert_eq!(now, V1_GOLDEN, "v1 clips changed: [{}]", hex.join(", "));
}

#[test]
fn v2_clips_depend_on_seed_and_index_and_keep_the_observables() {
    let ctx = common::ctx();
    let v2 = WorldSimulator::with_world(&ctx, &right_hand(), 8, World::V2).unwrap();
    let v1 = WorldSimulator::new(&ctx, &right_hand(), 8).unwrap();
    for i in 0..3 {
        let a = v2.simulate(4, i).unwrap();
        let b = v2.simulate(4, i).unwrap();
        assert_eq!(a.clip, b.clip, "clip {i}: same (seed, index), same clip");
        assert_eq!((a.grasp, a.motion_variant), (b.grasp, b.motion_variant));
        assert_eq!(a.world, World::V2);
        assert_ne!(
            a.clip.trajectory,
            v2.simulate(5, i).unwrap().clip.trajectory,
            "the seed matters"
        );
        // v2 draws its own choices after v1's stream: the task, scene,
        // object instance and first camera are the v1 clip's.
        let old = v1.simulate(4, i).unwrap();
        assert_eq!(a.clip.labels, old.clip.labels, "clip {i}: labels");
        assert_eq!(
            a.clip.image_features_nohand, old.clip.image_features_nohand,
            "clip {i}: the first image without the hand"
        );
        assert_ne!(a.clip.trajectory, old.clip.trajectory, "clip {i}");
    }
    assert_ne!(
        v2.simulate(4, 0).unwrap().clip.trajectory,
        v2.simulate(4, 1).unwrap().clip.trajectory
    );
}

/// `per_action` clips of every action (round-robin over its tasks) show at
/// least two grasps and two motion variants.
#[test]
fn every_action_has_several_grasps_and_motions_in_the_data() {
    let ctx = common::ctx();
    let mut sim = WorldSimulator::with_world(&ctx, &right_hand(), 2, World::V2).unwrap();
    let tasks = taxonomy::tasks();
    let per_action = 24;
    for a in 0..24u32 {
        let of_action: Vec<u32> = (0..tasks.len() as u32)
            .filter(|&t| tasks[t as usize].action == a)
            .collect();
        let mut grasps = std::collections::BTreeSet::new();
        let mut motions = std::collections::BTreeSet::new();
        for j in 0..per_action {
            sim.task_override = Some(of_action[j % of_action.len()]);
            let c = sim.simulate(3, (a as u64) * 1000 + j as u64).unwrap();
            assert_eq!(c.clip.labels.action, a);
            grasps.insert(c.grasp.index());
            motions.insert(c.motion_variant);
        }
        let name = taxonomy::ACTIONS[a as usize].name;
        assert!(
            grasps.len() >= 2,
            "{name}: grasps {grasps:?} in {per_action} clips"
        );
        assert!(
            motions.len() >= 2,
            "{name}: motion variants {motions:?} in {per_action} clips"
        );
    }
    let err = {
        sim.task_override = Some(tasks.len() as u32);
        sim.simulate(3, 0).err().unwrap()
    };
    assert!(format!("{err:#}").contains("task override"), "{err:#}");
}

/// The object is informative about the grasp: for most actions two of its
/// objects have clearly different grasp odds, and no grasp is certain.
#[test]
fn the_object_shifts_the_grasp_odds() {
    let tasks = taxonomy::tasks();
    let mut informative = 0;
    for a in 0..24u32 {
        let dists: Vec<Vec<f32>> = tasks
            .iter()
            .filter(|t| t.action == a)
            .map(|t| {
                let s = OBJECTS[t.object as usize].shape.primitive(1.0);
                let half = half_extents(s);
                let p = grasp_probabilities(a, t.object, half);
                let total: f32 = p.iter().map(|(_, q)| q).sum();
                assert!((total - 1.0).abs() < 1e-5);
                assert!(
                    p.iter().all(|&(_, q)| q > 0.04 && q < 0.95),
                    "action {a}: {p:?}"
                );
                p.iter().map(|(_, q)| *q).collect()
            })
            .collect();
        let far = dists.iter().any(|x| {
            dists
                .iter()
                .any(|y| x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f32>() > 0.3)
        });
        informative += far as usize;
    }
    assert!(
        informative >= 16,
        "{informative} of 24 actions have objects with grasp odds 0.3 apart (L1)"
    );
}

fn half_extents(p: latentact::render::Primitive) -> [f32; 3] {
    use latentact::render::Primitive::*;
    match p {
        Box { size } => [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
        Sphere { radius } => [radius; 3],
        Cylinder { radius, height } => [radius, radius, height / 2.0],
        Capsule { radius, length } => [length / 2.0 + radius, radius, radius],
        Torus {
            major_radius,
            minor_radius,
        } => [
            major_radius + minor_radius,
            major_radius + minor_radius,
            minor_radius,
        ],
    }
}

#[test]
fn phases_have_per_clip_timing() {
    let mut rng = latentact::nn::HostRng::new(9);
    let mut onsets = Vec::new();
    for k in 0..200 {
        let releases = k % 2 == 0;
        let t = Timing::draw(&mut rng, releases);
        assert!(
            (v2::ONSET_RANGE.0..=v2::ONSET_RANGE.1).contains(&t.onset),
            "{t:?}"
        );
        assert!(t.end > t.onset && t.release >= t.end, "{t:?}");
        if releases {
            assert!(t.release <= 1.0 - v2::MIN_WITHDRAW + 1e-6, "{t:?}");
        } else {
            assert_eq!(t.release, 1.0);
        }
        onsets.push(t.onset);
    }
    let mean = onsets.iter().sum::<f32>() / onsets.len() as f32;
    let sd = (onsets.iter().map(|o| (o - mean).powi(2)).sum::<f32>() / onsets.len() as f32).sqrt();
    assert!(sd > 0.05, "onsets vary per clip: sd {sd}");
}

/// The label noise is what docs/synthetic-world.md states: about 0.8 cm of
/// per-frame PA-MPJPE (HaMeR's published error on hand-object data), and
/// contacts that differ from the true hand's.
#[test]
fn label_noise_has_the_stated_size() {
    let ctx = common::ctx();
    let n = label_noise_size(&ctx, &right_hand(), 8, 2, 12).unwrap();
    assert!(
        (0.65..=0.9).contains(&n.frame_pa_mpjpe_cm),
        "per-frame PA-MPJPE of the label noise {:.3} cm",
        n.frame_pa_mpjpe_cm
    );
    assert!(n.mpjpe_cm > n.frame_pa_mpjpe_cm, "{n:?}");
    assert!(
        (0.5..0.98).contains(&n.contact_f1),
        "contact F1 against the true hand {:.3}",
        n.contact_f1
    );
}

/// At equal clip counts on the same tasks: in v2 the per-(action, object)
/// train mean is clearly better than the global train mean (structure to
/// learn), and the per-action mean is clearly worse than in v1 (one mean
/// per action no longer fits).
#[test]
fn train_means_show_structure_and_one_mean_per_action_no_longer_fits() {
    let ctx = common::ctx();
    let actions: Vec<u32> = (0..24).step_by(2).collect();
    let tasks = spread_tasks(&actions, 3);
    let stats = |world: World| {
        let dir =
            std::env::temp_dir().join(format!("latentact-v2-means-{world}-{}", std::process::id()));
        let config = BaselineConfig {
            world,
            frames: 8,
            seed: 1,
            tasks: tasks.clone(),
            clips_per_task: 10,
            held_out_per_task: 3,
        };
        let m = mean_baselines(&ctx, &right_hand(), &config, &dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        m
    };
    let v1 = stats(World::V1);
    let v2 = stats(World::V2);
    assert_eq!(v1.held_out_clips, v2.held_out_clips);
    let show = format!("v1 {v1:?}\nv2 {v2:?}");
    assert!(
        v2.task.mpjpe_cm <= TASK_VS_GLOBAL * v2.global.mpjpe_cm,
        "v2 per-(action, object) mean not clearly better than the global mean\n{show}"
    );
    assert!(
        v2.task_grasp.mpjpe_cm <= GRASP_VS_TASK * v2.task.mpjpe_cm,
        "v2: knowing the grasp is not worth much on top of the task\n{show}"
    );
    assert!(
        v2.action.mpjpe_cm >= ACTION_V2_VS_V1 * v1.action.mpjpe_cm,
        "v2 per-action mean not clearly worse than v1's\n{show}"
    );
    assert!(
        v2.action.pa_mpjpe_cm >= ACTION_V2_VS_V1 * v1.action.pa_mpjpe_cm,
        "v2 per-action mean's PA-MPJPE not clearly worse than v1's\n{show}"
    );
}

/// "Clearly better": at most this fraction of the global mean's MPJPE
/// (measured 0.78 at T = 30 with 24 actions × 3 objects × 12 clips; the
/// object shifts the grasp odds without fixing the grasp, so the task mean
/// gains less over the global mean than in v1, where it is 0.27).
const TASK_VS_GLOBAL: f64 = 0.85;
/// "Clearly worse": at least this multiple of v1's per-action MPJPE and
/// PA-MPJPE (measured 2.1 and 4.8 at T = 30).
const ACTION_V2_VS_V1: f64 = 1.25;
/// The grasp (which the first image and the contact point show) is worth
/// reading: the per-(action, object, grasp) mean is at most this fraction of
/// the per-(action, object) mean's MPJPE.
const GRASP_VS_TASK: f64 = 0.9;
