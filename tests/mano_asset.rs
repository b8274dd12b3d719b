//! The bundled procedural right hand (mesh, tree, weights, regressor, blend
//! shapes, poses through the LBS kernel), the asset file format (round trip
//! and every validation error), and `latentact mano export|check|lbs`.

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::process::Command;

use common::{assert_close, ctx, rand_vec};
use latentact::mano::asset::{NUM_FACES, WEIGHT_SUM_TOLERANCE};
use latentact::mano::{poses, procedural::right_hand, ManoAsset};
use latentact::ops::lbs::{
    keypoints21, ManoArrays, MANO_FINGERTIPS, MANO_PARENTS, NUM_BETAS, NUM_JOINTS,
    NUM_POSE_FEATURES, NUM_VERTS, POSE_DIM,
};
use latentact::tensor_io::{read_safetensors, write_safetensors, HostTensor};
use latentact::Tensor;
use safetensors::Dtype;

/// Metres: f32 skinning of a ~0.2 m hand through chains of 4 transforms.
const ATOL: f32 = 1e-5;
/// Zero pose: only f32 roundings of sums of weights (≈ 1) times positions.
const REST_ATOL: f32 = 1e-6;

type V3 = [f64; 3];

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-mano-asset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn vertex(a: &ManoArrays, v: usize) -> V3 {
    [0, 1, 2].map(|c| a.v_template[v * 3 + c] as f64)
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dist(a: V3, b: V3) -> f64 {
    dot(sub(a, b), sub(a, b)).sqrt()
}

/// J_regressor · v_template in f64.
fn rest_joints(a: &ManoArrays) -> Vec<V3> {
    (0..NUM_JOINTS)
        .map(|j| {
            let mut p = [0.0; 3];
            for v in 0..NUM_VERTS {
                let w = a.j_regressor[j * NUM_VERTS + v] as f64;
                for (c, pc) in p.iter_mut().enumerate() {
                    *pc += w * a.v_template[v * 3 + c] as f64;
                }
            }
            p
        })
        .collect()
}

fn dominant_joint(a: &ManoArrays, v: usize) -> usize {
    let row = &a.weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
    (0..NUM_JOINTS)
        .max_by(|&i, &j| row[i].total_cmp(&row[j]))
        .unwrap()
}

/// MANO joints of each finger, in `MANO_FINGERTIPS` order (thumb, index,
/// middle, ring, pinky).
const FINGER_JOINTS: [[usize; 3]; 5] =
    [[13, 14, 15], [1, 2, 3], [4, 5, 6], [10, 11, 12], [7, 8, 9]];

#[test]
fn counts_shapes_and_determinism() {
    let asset = right_hand();
    let a = &asset.arrays;
    assert_eq!(a.v_template.len(), NUM_VERTS * 3);
    assert_eq!(a.shapedirs.len(), NUM_VERTS * 3 * NUM_BETAS);
    assert_eq!(a.posedirs.len(), NUM_VERTS * 3 * NUM_POSE_FEATURES);
    assert_eq!(a.j_regressor.len(), NUM_JOINTS * NUM_VERTS);
    assert_eq!(a.weights.len(), NUM_VERTS * NUM_JOINTS);
    assert_eq!(asset.faces.len(), NUM_FACES);
    assert_eq!(a.parents, MANO_PARENTS.to_vec());
    asset.validate("procedural hand").unwrap();
    assert!(right_hand() == asset, "two builds differ");
}

#[test]
fn mesh_is_closed_but_for_the_wrist_opening() {
    let asset = right_hand();
    let a = &asset.arrays;
    // Directed edge uses per undirected edge.
    let mut edges: HashMap<(u32, u32), Vec<(u32, u32)>> = HashMap::new();
    for tri in &asset.faces {
        for k in 0..3 {
            let (p, q) = (tri[k], tri[(k + 1) % 3]);
            edges.entry((p.min(q), p.max(q))).or_default().push((p, q));
        }
    }
    let mut boundary = Vec::new();
    for (e, uses) in &edges {
        match uses.len() {
            1 => boundary.push(uses[0]),
            2 => assert_ne!(
                uses[0], uses[1],
                "edge {e:?}: both faces run it the same way"
            ),
            n => panic!("edge {e:?} is shared by {n} faces"),
        }
    }
    // The opening: 16 edges forming one simple loop.
    assert_eq!(boundary.len(), 16, "open edges");
    let next: HashMap<u32, u32> = boundary.iter().copied().collect();
    assert_eq!(next.len(), 16, "a boundary vertex starts two open edges");
    let start = boundary[0].0;
    let (mut v, mut steps) = (start, 0);
    loop {
        v = next[&v];
        steps += 1;
        if v == start {
            break;
        }
        assert!(steps < 16, "the open edges do not close into one loop");
    }
    assert_eq!(steps, 16, "the open edges form more than one loop");
    // A disk: V − E + F = 1, every vertex used.
    let used: std::collections::HashSet<u32> = asset.faces.iter().flatten().copied().collect();
    assert_eq!(used.len(), NUM_VERTS, "unreferenced vertices");
    let euler = NUM_VERTS as i64 - edges.len() as i64 + asset.faces.len() as i64;
    assert_eq!(euler, 1, "Euler characteristic");
    // Vertex links are single fans (no pinched vertices): at an interior
    // vertex the incident faces form one cycle, at a boundary vertex one path.
    let mut around: HashMap<u32, Vec<(u32, u32)>> = HashMap::new();
    for tri in &asset.faces {
        for k in 0..3 {
            around
                .entry(tri[k])
                .or_default()
                .push((tri[(k + 1) % 3], tri[(k + 2) % 3]));
        }
    }
    for (v, fan) in &around {
        let link: HashMap<u32, u32> = fan.iter().copied().collect();
        let (mut cur, mut n) = (fan[0].0, 0);
        while let Some(&nx) = link.get(&cur) {
            cur = nx;
            n += 1;
            if cur == fan[0].0 || n > fan.len() {
                break;
            }
        }
        let on_boundary = next.contains_key(v);
        if !on_boundary {
            assert_eq!(n, fan.len(), "vertex {v}: its faces do not form one fan");
        }
    }
    // Outward orientation (the opening fanned shut) and no degenerate triangles.
    let centre = {
        let mut c = [0.0; 3];
        for &(p, _) in &boundary {
            let q = vertex(a, p as usize);
            (0..3).for_each(|k| c[k] += q[k] / 16.0);
        }
        c
    };
    let mut volume = 0.0;
    let mut min_area = f64::MAX;
    for tri in &asset.faces {
        let [p, q, r] = tri.map(|v| sub(vertex(a, v as usize), centre));
        volume += dot(p, cross(q, r)) / 6.0;
        let n = cross(sub(q, p), sub(r, p));
        min_area = min_area.min(0.5 * dot(n, n).sqrt());
    }
    assert!(
        (1.5e-4..6e-4).contains(&volume),
        "enclosed volume {volume} m³ (an adult hand is ~3-4e-4)"
    );
    assert!(min_area > 2e-7, "smallest triangle {min_area} m²");
}

#[test]
fn joints_sit_like_a_right_hand() {
    let asset = right_hand();
    let a = &asset.arrays;
    let j = rest_joints(a);
    let tip = |f: usize| vertex(a, MANO_FINGERTIPS[f] as usize);
    // Fingers along −x, thumb on +z, index radial of middle of ring of pinky.
    for (f, chain) in FINGER_JOINTS.iter().enumerate() {
        let x: Vec<f64> = chain.iter().map(|&k| j[k][0]).chain([tip(f)[0]]).collect();
        assert!(
            x.windows(2).all(|w| w[1] < w[0]),
            "finger {f}: x along the chain {x:?}"
        );
        assert!(j[0][0] > x[0], "the wrist is proximal of finger {f}");
    }
    let z = |k: usize| j[k][2];
    assert!(z(13) > z(1) && z(1) > z(4) && z(4) > z(10) && z(10) > z(7));
    // Proportions (adult hand): palm ~9 cm long, fingers 6-9 cm.
    let palm = dist(j[0], j[4]);
    assert!(
        (0.085..0.10).contains(&palm),
        "wrist to middle knuckle {palm} m"
    );
    for (f, chain) in FINGER_JOINTS.iter().enumerate().skip(1) {
        let len = dist(j[chain[0]], tip(f));
        assert!((0.06..0.09).contains(&len), "finger {f} is {len} m long");
    }
    let width = (0..NUM_VERTS)
        .filter(|&v| (vertex(a, v)[0] - j[4][0]).abs() < 0.03 && dominant_joint(a, v) == 0)
        .map(|v| vertex(a, v)[2])
        .fold((f64::MAX, f64::MIN), |(lo, hi), z| (lo.min(z), hi.max(z)));
    let width = width.1 - width.0;
    assert!(
        (0.07..0.09).contains(&width),
        "palm width at the knuckles {width} m"
    );
}

#[test]
fn weights_are_smooth_and_regressor_rows_are_local_averages() {
    let asset = right_hand();
    let a = &asset.arrays;
    for v in 0..NUM_VERTS {
        let row = &a.weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
        let sum: f32 = row.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5, "weights row {v} sums to {sum}");
        assert!(row.iter().all(|&w| w >= 0.0), "weights row {v}: {row:?}");
    }
    // Smooth: along any edge no weight jumps by more than 0.6 (the largest,
    // 0.5, are across the one-cell webs between two finger roots).
    let mut worst = 0.0f32;
    for tri in &asset.faces {
        for k in 0..3 {
            let (p, q) = (tri[k] as usize, tri[(k + 1) % 3] as usize);
            for j in 0..NUM_JOINTS {
                worst = worst
                    .max((a.weights[p * NUM_JOINTS + j] - a.weights[q * NUM_JOINTS + j]).abs());
            }
        }
    }
    assert!(worst < 0.6, "a weight jumps by {worst} across an edge");
    // Falling off along the chain: tips follow the last joint, the wrist
    // opening the wrist.
    for (f, chain) in FINGER_JOINTS.iter().enumerate() {
        let t = MANO_FINGERTIPS[f] as usize;
        assert!(
            a.weights[t * NUM_JOINTS + chain[2]] > 0.99,
            "tip {t} of finger {f}"
        );
    }
    let j = rest_joints(a);
    for (jj, &joint_pos) in j.iter().enumerate().take(NUM_JOINTS) {
        let row = &a.j_regressor[jj * NUM_VERTS..(jj + 1) * NUM_VERTS];
        let sum: f64 = row.iter().map(|&w| w as f64).sum();
        assert!(
            (sum - 1.0).abs() < 1e-5,
            "J_regressor row {jj} sums to {sum}"
        );
        assert!(
            row.iter().all(|&w| w >= 0.0),
            "J_regressor row {jj} has a negative entry"
        );
        for (v, &w) in row.iter().enumerate() {
            if w > 0.0 {
                let d = dist(vertex(a, v), joint_pos);
                assert!(
                    d < 0.035,
                    "joint {jj} regresses from vertex {v}, {d} m away"
                );
            }
        }
    }
}

#[test]
fn fingertip_ids_are_the_extremes_of_their_fingers() {
    let asset = right_hand();
    let a = &asset.arrays;
    let j = rest_joints(a);
    for (f, chain) in FINGER_JOINTS.iter().enumerate() {
        let tip = MANO_FINGERTIPS[f] as usize;
        let last = chain[2];
        let dir = sub(vertex(a, tip), j[last]);
        let members: Vec<usize> = (0..NUM_VERTS)
            .filter(|&v| dominant_joint(a, v) == last)
            .collect();
        assert!(
            members.len() > 20,
            "finger {f} has {} distal vertices",
            members.len()
        );
        let best = members
            .iter()
            .copied()
            .max_by(|&p, &q| dot(vertex(a, p), dir).total_cmp(&dot(vertex(a, q), dir)))
            .unwrap();
        assert_eq!(
            best, tip,
            "finger {f}: the extreme vertex along its distal phalanx"
        );
    }
}

#[test]
fn blend_shapes_are_meaningful_and_orthogonal() {
    let asset = right_hand();
    let a = &asset.arrays;
    let mode = |l: usize| -> Vec<f64> {
        (0..NUM_VERTS * 3)
            .map(|i| a.shapedirs[i * NUM_BETAS + l] as f64)
            .collect()
    };
    let modes: Vec<Vec<f64>> = (0..NUM_BETAS).map(mode).collect();
    let norm = |m: &[f64]| m.iter().map(|x| x * x).sum::<f64>().sqrt();
    for (l, m) in modes.iter().enumerate() {
        let rms = norm(m) / (NUM_VERTS as f64).sqrt();
        assert!(
            (2e-4..6e-3).contains(&rms),
            "beta {l}: RMS displacement {rms} m per unit"
        );
        for (k, other) in modes.iter().enumerate().take(l) {
            let cos =
                m.iter().zip(other).map(|(x, y)| x * y).sum::<f64>() / (norm(m) * norm(other));
            assert!(cos.abs() < 1e-3, "betas {k} and {l}: cosine {cos}");
        }
    }
    // β0 = +1 grows the hand by about 4%; β1 = +1 lengthens the middle finger.
    let shaped = |l: usize, b: f64, v: usize| -> V3 {
        let p = vertex(a, v);
        [0, 1, 2].map(|c| p[c] + b * a.shapedirs[(v * 3 + c) * NUM_BETAS + l] as f64)
    };
    let extent = |l: usize, b: f64| {
        let xs: Vec<f64> = (0..NUM_VERTS).map(|v| shaped(l, b, v)[0]).collect();
        xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min)
    };
    let growth = extent(0, 1.0) / extent(0, 0.0) - 1.0;
    assert!(
        (0.02..0.06).contains(&growth),
        "beta 0 grows the length by {growth}"
    );
    let middle_tip = MANO_FINGERTIPS[2] as usize;
    let finger = |b: f64| -> f64 {
        // Middle finger: knuckle (regressed with the same β) to tip.
        let mut knuckle = [0.0; 3];
        for v in 0..NUM_VERTS {
            let w = a.j_regressor[4 * NUM_VERTS + v] as f64;
            let p = shaped(1, b, v);
            (0..3).for_each(|c| knuckle[c] += w * p[c]);
        }
        dist(shaped(1, b, middle_tip), knuckle)
    };
    let stretch = finger(1.0) - finger(0.0);
    assert!(
        (0.002..0.01).contains(&stretch),
        "beta 1 lengthens the middle finger by {stretch} m (rest {} m)",
        finger(0.0)
    );
}

#[test]
fn pose_correctives_are_small_and_local() {
    let asset = right_hand();
    let a = &asset.arrays;
    let max = a.posedirs.iter().fold(0.0f32, |m, &x| m.max(x.abs()));
    assert!(max > 1e-4 && max < 0.02, "largest posedirs entry {max}");
    let nonzero = a.posedirs.iter().filter(|&&x| x != 0.0).count();
    let share = nonzero as f64 / a.posedirs.len() as f64;
    assert!(share < 0.15, "{share} of posedirs is non-zero");
    // A 90° bend of index2 moves only vertices near it, by under 5 mm.
    let (c, s) = (0.0f64, 1.0f64);
    let r = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let j = rest_joints(a);
    let joint = 2;
    let mut far_moved = 0.0f64;
    let mut near_moved = 0.0f64;
    for v in 0..NUM_VERTS {
        let mut d = [0.0f64; 3];
        for (cc, dc) in d.iter_mut().enumerate() {
            for (p, rp) in r.iter().enumerate() {
                for (q, &rpq) in rp.iter().enumerate() {
                    let feature = rpq - if p == q { 1.0 } else { 0.0 };
                    let k = 9 * (joint - 1) + 3 * p + q;
                    *dc += a.posedirs[(v * 3 + cc) * NUM_POSE_FEATURES + k] as f64 * feature;
                }
            }
        }
        let m = dot(d, d).sqrt();
        if dist(vertex(a, v), j[joint]) > 0.02 {
            far_moved = far_moved.max(m);
        } else {
            near_moved = near_moved.max(m);
        }
    }
    assert!(
        far_moved == 0.0,
        "a vertex 2 cm from the joint moves by {far_moved} m"
    );
    assert!(
        near_moved > 2e-4 && near_moved < 5e-3,
        "near the joint: {near_moved} m"
    );
}

struct Skinned {
    vertices: Vec<f32>,
    joints: Vec<f32>,
    keypoints: Vec<f32>,
}

fn skin(asset: &ManoAsset, pose: &[f32], betas: &[f32], trans: &[f32]) -> Skinned {
    let ctx = ctx();
    let n = pose.len() / POSE_DIM;
    let model = asset.model(&ctx).unwrap();
    let out = model
        .forward(
            &Tensor::from_slice(&ctx, pose, &[n, POSE_DIM]).unwrap(),
            &Tensor::from_slice(&ctx, betas, &[n, NUM_BETAS]).unwrap(),
            &Tensor::from_slice(&ctx, trans, &[n, 3]).unwrap(),
        )
        .unwrap();
    let kp = keypoints21(&out.vertices, &out.joints, &MANO_FINGERTIPS).unwrap();
    Skinned {
        vertices: out.vertices.to_vec().unwrap(),
        joints: out.joints.to_vec().unwrap(),
        keypoints: kp.to_vec().unwrap(),
    }
}

#[test]
fn rest_pose_returns_the_template_and_regressed_joints() {
    let asset = right_hand();
    let a = &asset.arrays;
    let trans = [0.1f32, -0.2, 0.3];
    let out = skin(
        &asset,
        &[0.0; POSE_DIM * 2],
        &[0.0; NUM_BETAS * 2],
        &[[0.0; 3], trans].concat(),
    );
    let j: Vec<f32> = rest_joints(a).iter().flatten().map(|&x| x as f32).collect();
    assert_close(
        "rest vertices",
        &out.vertices[..NUM_VERTS * 3],
        &a.v_template,
        REST_ATOL,
        0.0,
    );
    assert_close(
        "rest joints",
        &out.joints[..NUM_JOINTS * 3],
        &j,
        REST_ATOL,
        0.0,
    );
    let shifted: Vec<f32> = a
        .v_template
        .iter()
        .enumerate()
        .map(|(i, &x)| x + trans[i % 3])
        .collect();
    assert_close(
        "shifted vertices",
        &out.vertices[NUM_VERTS * 3..],
        &shifted,
        REST_ATOL,
        0.0,
    );
    // keypoints21: the OpenPose order with the fingertip vertices.
    let kp = &out.keypoints[..21 * 3];
    for &(k, src) in [
        (4usize, 745usize),
        (8, 317),
        (12, 444),
        (16, 556),
        (20, 673),
    ]
    .iter()
    {
        assert_close(
            &format!("keypoint {k}"),
            &kp[k * 3..k * 3 + 3],
            &a.v_template[src * 3..src * 3 + 3],
            REST_ATOL,
            0.0,
        );
    }
    assert_close("keypoint 0 is the wrist", &kp[..3], &j[..3], REST_ATOL, 0.0);
}

#[test]
fn named_poses_are_plausible_and_match_the_reference() {
    let asset = right_hand();
    let a = &asset.arrays;
    let names = ["flat", "fist", "pinch", "point"];
    let pose: Vec<f32> = names
        .iter()
        .flat_map(|n| *poses::by_name(n).unwrap())
        .collect();
    let n = names.len();
    let out = skin(&asset, &pose, &vec![0.0; n * NUM_BETAS], &vec![0.0; n * 3]);
    assert!(
        out.vertices.iter().all(|x| x.is_finite()),
        "NaN in posed vertices"
    );
    let reference = latentact_reference::lbs::Model {
        v_template: &a.v_template,
        shapedirs: &a.shapedirs,
        posedirs: &a.posedirs,
        j_regressor: &a.j_regressor,
        weights: &a.weights,
        parents: &a.parents,
        num_betas: NUM_BETAS,
    };
    let (rv, rj) = latentact_reference::lbs::lbs(
        &reference,
        &pose,
        &vec![0.0; n * NUM_BETAS],
        &vec![0.0; n * 3],
        n,
    );
    assert_close(
        "named poses vs reference: vertices",
        &out.vertices,
        &rv,
        ATOL,
        0.0,
    );
    assert_close(
        "named poses vs reference: joints",
        &out.joints,
        &rj,
        ATOL,
        0.0,
    );

    let at = |b: usize, v: usize| -> V3 {
        [0, 1, 2].map(|c| out.vertices[(b * NUM_VERTS + v) * 3 + c] as f64)
    };
    let joint = |b: usize, j: usize| -> V3 {
        [0, 1, 2].map(|c| out.joints[(b * NUM_JOINTS + j) * 3 + c] as f64)
    };
    // Palm centre: the mean of the wrist and the four knuckles (they do not
    // move: the global orientation is zero).
    let centre = |b: usize| -> V3 {
        let mut c = [0.0; 3];
        for j in [0, 1, 4, 7, 10] {
            (0..3).for_each(|k| c[k] += joint(b, j)[k] / 5.0);
        }
        c
    };
    let tip = |b: usize, f: usize| at(b, MANO_FINGERTIPS[f] as usize);
    let (fist, pinch, point) = (1, 2, 3);
    for f in 1..5 {
        let d = dist(tip(fist, f), centre(fist));
        assert!(
            d < 0.04,
            "fist: fingertip {f} is {d} m from the palm centre"
        );
        assert!(
            tip(fist, f)[1] < centre(fist)[1],
            "fist: fingertip {f} is on the palm side"
        );
    }
    let d = dist(tip(pinch, 0), tip(pinch, 1));
    assert!(d < 0.015, "pinch: thumb and index tips are {d} m apart");
    assert!(
        dist(tip(point, 1), centre(point)) > 0.08,
        "point: the index is extended"
    );
    for f in 2..5 {
        let d = dist(tip(point, f), centre(point));
        assert!(
            d < 0.04,
            "point: fingertip {f} is {d} m from the palm centre"
        );
    }
    // The flat pose is the template.
    assert_close(
        "flat",
        &out.vertices[..NUM_VERTS * 3],
        &a.v_template,
        REST_ATOL,
        0.0,
    );
}

#[test]
fn random_poses_and_shapes_stay_finite_and_attached() {
    let asset = right_hand();
    let n = 16;
    let pose: Vec<f32> = rand_vec(n * POSE_DIM, 7).iter().map(|x| x * 1.2).collect();
    let betas: Vec<f32> = rand_vec(n * NUM_BETAS, 8).iter().map(|x| x * 2.0).collect();
    let out = skin(&asset, &pose, &betas, &vec![0.0; n * 3]);
    assert!(out
        .vertices
        .iter()
        .chain(&out.joints)
        .all(|x| x.is_finite()));
    for b in 0..n {
        let wrist: V3 = [0, 1, 2].map(|c| out.joints[b * NUM_JOINTS * 3 + c] as f64);
        for v in 0..NUM_VERTS {
            let p: V3 = [0, 1, 2].map(|c| out.vertices[(b * NUM_VERTS + v) * 3 + c] as f64);
            assert!(
                dist(p, wrist) < 0.25,
                "item {b}: vertex {v} is {} m from the wrist",
                dist(p, wrist)
            );
        }
    }
}

#[test]
fn asset_file_round_trip() {
    let mut asset = right_hand();
    let path = scratch("round_trip.safetensors");
    asset.save(&path).unwrap();
    assert!(
        ManoAsset::load(&path).unwrap() == asset,
        "procedural asset round trip"
    );
    // With the optional PCA basis.
    asset.hands_components = Some(rand_vec(45 * 45, 3));
    asset.hands_mean = Some(rand_vec(45, 4));
    asset.save(&path).unwrap();
    assert!(
        ManoAsset::load(&path).unwrap() == asset,
        "round trip with hands_components"
    );
    // The generic reader and `kernel run lbs`'s model builder accept it too.
    let named = read_safetensors(&path).unwrap();
    assert!(ManoArrays::from_named(&named).unwrap() == asset.arrays);
    // i32 root −1 in the file.
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let parents = st.tensor("kintree_parents").unwrap();
    assert_eq!(parents.dtype(), Dtype::I32);
    assert_eq!(&parents.data()[..4], &(-1i32).to_le_bytes());
}

/// A raw tensor for hand-made files.
struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn raw_f32(shape: &[usize], data: &[f32]) -> Raw {
    Raw {
        dtype: Dtype::F32,
        shape: shape.to_vec(),
        bytes: bytemuck::cast_slice(data).to_vec(),
    }
}

fn good_tensors() -> BTreeMap<String, Raw> {
    let asset = right_hand();
    let a = &asset.arrays;
    let mut t = BTreeMap::new();
    t.insert("v_template".into(), raw_f32(&[778, 3], &a.v_template));
    t.insert("shapedirs".into(), raw_f32(&[778, 3, 10], &a.shapedirs));
    t.insert("posedirs".into(), raw_f32(&[778, 3, 135], &a.posedirs));
    t.insert("J_regressor".into(), raw_f32(&[16, 778], &a.j_regressor));
    t.insert("weights".into(), raw_f32(&[778, 16], &a.weights));
    let parents: Vec<i64> = a.parents.clone();
    t.insert(
        "kintree_parents".into(),
        Raw {
            dtype: Dtype::I64,
            shape: vec![16],
            bytes: bytemuck::cast_slice(&parents).to_vec(),
        },
    );
    let faces: Vec<u32> = asset.faces.iter().flatten().copied().collect();
    t.insert(
        "faces".into(),
        Raw {
            dtype: Dtype::U32,
            shape: vec![1538, 3],
            bytes: bytemuck::cast_slice(&faces).to_vec(),
        },
    );
    t
}

fn file_from(tensors: &BTreeMap<String, Raw>, name: &str) -> PathBuf {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(k, r)| {
            let view =
                safetensors::tensor::TensorView::new(r.dtype, r.shape.clone(), &r.bytes).unwrap();
            (k.clone(), view)
        })
        .collect();
    let path = scratch(name);
    std::fs::write(&path, safetensors::serialize(views, None).unwrap()).unwrap();
    path
}

#[track_caller]
fn assert_load_error(tensors: &BTreeMap<String, Raw>, name: &str, needles: &[&str]) {
    let path = file_from(tensors, name);
    let err = format!("{:#}", ManoAsset::load(&path).expect_err(name));
    for needle in [name].iter().chain(needles) {
        assert!(
            err.contains(needle),
            "{name}: {err:?} should mention {needle:?}"
        );
    }
}

fn edit_f32(t: &mut BTreeMap<String, Raw>, key: &str, index: usize, value: f32) {
    let r = t.get_mut(key).unwrap();
    r.bytes[index * 4..index * 4 + 4].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn the_hand_made_file_loads() {
    // The fixture itself is valid (u32 faces, i64 parents with −1): the
    // failures below are due to the edits alone.
    let path = file_from(&good_tensors(), "good.safetensors");
    assert!(ManoAsset::load(&path).unwrap().arrays == right_hand().arrays);
}

#[test]
fn validation_errors_name_the_problem() {
    let mut t = good_tensors();
    t.remove("posedirs");
    assert_load_error(&t, "missing.safetensors", &["missing tensor \"posedirs\""]);

    let mut t = good_tensors();
    t.insert("v_template".into(), raw_f32(&[778, 2], &vec![0.0; 778 * 2]));
    assert_load_error(
        &t,
        "shape.safetensors",
        &["\"v_template\"", "[778, 2]", "expected [778, 3]"],
    );

    let mut t = good_tensors();
    t.get_mut("faces").unwrap().dtype = Dtype::F32;
    assert_load_error(
        &t,
        "dtype_faces.safetensors",
        &["\"faces\"", "dtype F32", "integer"],
    );

    let mut t = good_tensors();
    t.get_mut("weights").unwrap().dtype = Dtype::I32;
    assert_load_error(
        &t,
        "dtype_weights.safetensors",
        &["\"weights\"", "dtype I32", "float"],
    );

    let mut t = good_tensors();
    edit_f32(&mut t, "posedirs", (12 * 3 + 1) * 135 + 40, f32::NAN);
    assert_load_error(
        &t,
        "nan.safetensors",
        &["\"posedirs\"", "non-finite", "NaN", "[12, 1, 40]"],
    );

    let mut t = good_tensors();
    edit_f32(&mut t, "v_template", 7, f32::INFINITY);
    assert_load_error(&t, "inf.safetensors", &["\"v_template\"", "inf", "[2, 1]"]);

    let mut t = good_tensors();
    t.get_mut("faces").unwrap().bytes[5 * 12..5 * 12 + 4].copy_from_slice(&900u32.to_le_bytes());
    assert_load_error(
        &t,
        "face_range.safetensors",
        &["\"faces\"", "face 5", "900", "out of range"],
    );

    let mut t = good_tensors();
    let faces: Vec<i32> = right_hand()
        .faces
        .iter()
        .flatten()
        .map(|&v| v as i32)
        .collect();
    let mut faces = faces;
    faces[3] = -3;
    t.insert(
        "faces".into(),
        Raw {
            dtype: Dtype::I32,
            shape: vec![1538, 3],
            bytes: bytemuck::cast_slice(&faces).to_vec(),
        },
    );
    assert_load_error(
        &t,
        "face_negative.safetensors",
        &["face 1", "-3", "out of range"],
    );

    let mut t = good_tensors();
    let mut parents = MANO_PARENTS.to_vec();
    parents[5] = 7;
    t.get_mut("kintree_parents").unwrap().bytes = bytemuck::cast_slice(&parents).to_vec();
    assert_load_error(
        &t,
        "tree.safetensors",
        &[
            "\"kintree_parents\"",
            "not a kinematic tree",
            "joint 5 has parent 7",
        ],
    );

    let mut t = good_tensors();
    let mut parents = MANO_PARENTS.to_vec();
    parents[0] = 0;
    t.get_mut("kintree_parents").unwrap().bytes = bytemuck::cast_slice(&parents).to_vec();
    assert_load_error(
        &t,
        "root.safetensors",
        &["not a kinematic tree", "joint 0 has parent 0"],
    );

    let mut t = good_tensors();
    edit_f32(&mut t, "weights", 3 * 16, 0.5);
    let row3: f32 = right_hand().arrays.weights[48..64]
        .iter()
        .skip(1)
        .sum::<f32>()
        + 0.5;
    assert!(
        (row3 - 1.0).abs() > WEIGHT_SUM_TOLERANCE,
        "the edit must break row 3"
    );
    assert_load_error(
        &t,
        "weights_sum.safetensors",
        &["\"weights\"", "row 3", "sums to"],
    );

    let mut t = good_tensors();
    t.insert(
        "hands_components".into(),
        raw_f32(&[45, 44], &vec![0.0; 45 * 44]),
    );
    assert_load_error(
        &t,
        "pca_shape.safetensors",
        &["\"hands_components\"", "[45, 44]"],
    );

    // Truncated and empty files.
    let good = std::fs::read(file_from(&good_tensors(), "whole.safetensors")).unwrap();
    for (name, len) in [
        ("truncated.safetensors", good.len() / 2),
        ("empty.safetensors", 0),
    ] {
        let path = scratch(name);
        std::fs::write(&path, &good[..len]).unwrap();
        let err = format!("{:#}", ManoAsset::load(&path).expect_err(name));
        assert!(
            err.contains(name) && err.contains("not a valid safetensors file"),
            "{err}"
        );
    }
    let missing = scratch("no-such-file.safetensors");
    let err = format!("{:#}", ManoAsset::load(&missing).expect_err("missing file"));
    assert!(err.contains("no-such-file.safetensors"), "{err}");
}

fn latentact() -> Command {
    Command::new(env!("CARGO_BIN_EXE_latentact"))
}

#[test]
fn cli_export_check_and_lbs() {
    let asset_path = scratch("cli_hand.safetensors");
    let o = latentact()
        .args(["mano", "export", "--out"])
        .arg(&asset_path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let asset = ManoAsset::load(&asset_path).unwrap();
    assert!(asset == right_hand(), "exported asset");
    let o = latentact()
        .args(["mano", "check"])
        .arg(&asset_path)
        .output()
        .unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("valid MANO asset"));

    // Three hands: flat, fist at a shape and offset, pinch.
    let pose: Vec<f32> = [poses::FLAT, poses::FIST, poses::PINCH].concat();
    let mut betas = vec![0.0f32; 3 * NUM_BETAS];
    betas[NUM_BETAS] = 1.5;
    let trans = vec![0.0, 0.0, 0.0, 0.05, -0.02, 0.3, 0.0, 0.0, 0.0];
    let params = scratch("cli_params.safetensors");
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "pose".to_string(),
        HostTensor::F32 {
            shape: vec![3, 48],
            data: pose.clone(),
        },
    );
    inputs.insert(
        "betas".to_string(),
        HostTensor::F32 {
            shape: vec![3, 10],
            data: betas.clone(),
        },
    );
    inputs.insert(
        "trans".to_string(),
        HostTensor::F32 {
            shape: vec![3, 3],
            data: trans.clone(),
        },
    );
    write_safetensors(&params, &inputs).unwrap();
    let want = skin(&asset, &pose, &betas, &trans);
    for with_mano in [false, true] {
        let out = scratch(&format!("cli_out_{with_mano}.safetensors"));
        let mut cmd = latentact();
        cmd.args(["mano", "lbs", "--params"])
            .arg(&params)
            .arg("--out")
            .arg(&out);
        if with_mano {
            cmd.arg("--mano").arg(&asset_path);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let got = read_safetensors(&out).unwrap();
        for (name, shape, data) in [
            ("vertices", vec![3, 778, 3], &want.vertices),
            ("joints", vec![3, 16, 3], &want.joints),
            ("keypoints21", vec![3, 21, 3], &want.keypoints),
        ] {
            match &got[name] {
                HostTensor::F32 { shape: s, data: d } => {
                    assert_eq!(s, &shape, "{name}");
                    assert_close(name, d, data, ATOL, 0.0);
                }
                other => panic!("{name}: {other:?}"),
            }
        }
    }
    // Only pose: betas and trans default to zero.
    let only_pose = scratch("cli_only_pose.safetensors");
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "pose".to_string(),
        HostTensor::F32 {
            shape: vec![1, 48],
            data: poses::FLAT.to_vec(),
        },
    );
    write_safetensors(&only_pose, &inputs).unwrap();
    let out = scratch("cli_only_pose_out.safetensors");
    let o = latentact()
        .args(["mano", "lbs", "--params"])
        .arg(&only_pose)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    match &read_safetensors(&out).unwrap()["vertices"] {
        HostTensor::F32 { data, .. } => {
            assert_close("pose only", data, &asset.arrays.v_template, REST_ATOL, 0.0)
        }
        other => panic!("{other:?}"),
    }

    // Errors: wrong betas shape; a broken asset.
    let mut inputs = BTreeMap::new();
    inputs.insert(
        "pose".to_string(),
        HostTensor::F32 {
            shape: vec![2, 48],
            data: vec![0.0; 96],
        },
    );
    inputs.insert(
        "betas".to_string(),
        HostTensor::F32 {
            shape: vec![2, 9],
            data: vec![0.0; 18],
        },
    );
    write_safetensors(&params, &inputs).unwrap();
    let o = latentact()
        .args(["mano", "lbs", "--params"])
        .arg(&params)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("\"betas\"")
            && err.contains("[2, 9]")
            && err.contains("[2, 10]"),
        "{err}"
    );
    let broken = scratch("cli_broken.safetensors");
    std::fs::write(&broken, b"not a safetensors file at all").unwrap();
    let o = latentact()
        .args(["mano", "check"])
        .arg(&broken)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("cli_broken.safetensors"),
        "{err}"
    );
}

#[test]
fn mano_render_writes_a_picture_of_each_pose() {
    let out =
        std::env::temp_dir().join(format!("latentact-mano-render-{}.png", std::process::id()));
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args([
            "mano",
            "render",
            "--poses",
            "flat,fist",
            "--size",
            "64",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).unwrap()));
    let info = decoder.read_info().unwrap().info().clone();
    // Two columns of 64-pixel views and two rows, with 4-pixel margins.
    assert!(
        info.width >= 128 && info.height >= 128,
        "{}x{}",
        info.width,
        info.height
    );
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_latentact"))
        .args(["mano", "render", "--poses", "wave", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && err.contains("unknown pose \"wave\"") && err.contains("pinch"),
        "{err}"
    );
}
