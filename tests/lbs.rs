//! MANO skinning against the f64 reference on a random but valid model
//! (MANO's sizes and tree, random vertices, normalised skinning weights,
//! a regressor that averages a few vertices per joint), plus properties that
//! hold for any model: rest pose, a pure global rotation, translation.

mod common;

use std::collections::BTreeMap;
use std::f32::consts::FRAC_PI_2;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::lbs::{
    keypoints21, lbs, lbs_with, ManoArrays, ManoModel, SkinKernel, MANO_FINGERTIPS, MANO_PARENTS,
    NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS, POSE_DIM,
};
use latentact::tensor_io::HostTensor;
use latentact::Tensor;
use latentact_reference::lbs as reference;

/// Metres: f32 chains of 16 rotations on a ~0.1 m hand stay well inside this.
const ATOL: f32 = 1e-5;
const RTOL: f32 = 0.0;
/// For outputs that are exact up to a few f32 roundings (rest pose, shifts).
const EXACT_ATOL: f32 = 1e-6;

/// Deterministic integers for picking vertices and joints.
fn picks(n: usize, modulo: usize, seed: u64) -> Vec<usize> {
    rand_vec(n, seed)
        .iter()
        .map(|v| (((v + 1.0) * 0.5 * modulo as f32) as usize).min(modulo - 1))
        .collect()
}

fn random_model(seed: u64) -> ManoArrays {
    let scale = |v: Vec<f32>, s: f32| v.into_iter().map(|x| x * s).collect::<Vec<f32>>();
    // Each joint averages 8 vertices (rows sum to 1, like MANO's regressor).
    let mut j_regressor = vec![0.0; NUM_JOINTS * NUM_VERTS];
    for (j, v) in picks(NUM_JOINTS * 8, NUM_VERTS, seed + 3)
        .iter()
        .enumerate()
    {
        j_regressor[(j / 8) * NUM_VERTS + v] += 0.125;
    }
    // Three joints per vertex with positive weights summing to 1.
    let mut weights = vec![0.0f32; NUM_VERTS * NUM_JOINTS];
    let joints = picks(NUM_VERTS * 3, NUM_JOINTS, seed + 4);
    let w = rand_vec(NUM_VERTS * 3, seed + 5);
    for v in 0..NUM_VERTS {
        let raw: Vec<f32> = (0..3).map(|k| w[v * 3 + k].abs() + 0.1).collect();
        let total: f32 = raw.iter().sum();
        for k in 0..3 {
            weights[v * NUM_JOINTS + joints[v * 3 + k]] += raw[k] / total;
        }
    }
    ManoArrays {
        v_template: scale(rand_vec(NUM_VERTS * 3, seed), 0.1),
        shapedirs: scale(rand_vec(NUM_VERTS * 3 * NUM_BETAS, seed + 1), 0.01),
        posedirs: scale(rand_vec(NUM_VERTS * 3 * NUM_POSE_FEATURES, seed + 2), 0.01),
        j_regressor,
        weights,
        parents: MANO_PARENTS.to_vec(),
    }
}

fn reference_model(m: &ManoArrays) -> reference::Model<'_> {
    reference::Model {
        v_template: &m.v_template,
        shapedirs: &m.shapedirs,
        posedirs: &m.posedirs,
        j_regressor: &m.j_regressor,
        weights: &m.weights,
        parents: &m.parents,
        num_betas: NUM_BETAS,
    }
}

struct Batch {
    pose: Vec<f32>,
    betas: Vec<f32>,
    trans: Vec<f32>,
}

fn random_batch(batch: usize, seed: u64) -> Batch {
    Batch {
        pose: rand_vec(batch * POSE_DIM, seed),
        betas: rand_vec(batch * NUM_BETAS, seed + 1)
            .iter()
            .map(|v| v * 2.0)
            .collect(),
        trans: rand_vec(batch * 3, seed + 2)
            .iter()
            .map(|v| v * 0.5)
            .collect(),
    }
}

fn run(model: &ManoModel, b: &Batch) -> (Vec<f32>, Vec<f32>) {
    run_with(model, b, SkinKernel::for_adapter(&ctx()))
}

fn run_with(model: &ManoModel, b: &Batch, kernel: SkinKernel) -> (Vec<f32>, Vec<f32>) {
    let ctx = ctx();
    let n = b.trans.len() / 3;
    let pose = Tensor::from_slice(&ctx, &b.pose, &[n, POSE_DIM]).unwrap();
    let betas = Tensor::from_slice(&ctx, &b.betas, &[n, NUM_BETAS]).unwrap();
    let trans = Tensor::from_slice(&ctx, &b.trans, &[n, 3]).unwrap();
    let out = lbs_with(model, &pose, &betas, &trans, kernel).unwrap();
    assert_eq!(out.vertices.shape(), &[n, NUM_VERTS, 3]);
    assert_eq!(out.joints.shape(), &[n, NUM_JOINTS, 3]);
    (out.vertices.to_vec().unwrap(), out.joints.to_vec().unwrap())
}

#[test]
fn batches_match_reference() {
    let ctx = ctx();
    let arrays = random_model(1);
    let model = ManoModel::new(&ctx, arrays.clone()).unwrap();
    let rm = reference_model(&arrays);
    for &batch in &[1usize, 7, 960] {
        let b = random_batch(batch, 10 + batch as u64);
        let (rv, rj) = reference::lbs(&rm, &b.pose, &b.betas, &b.trans, batch);
        for kernel in [SkinKernel::PerVertex, SkinKernel::Blocked] {
            let (v, j) = run_with(&model, &b, kernel);
            let what = format!("B={batch} {kernel:?}");
            assert_close(&format!("vertices {what}"), &v, &rv, ATOL, RTOL);
            assert_close(&format!("joints {what}"), &j, &rj, ATOL, RTOL);
        }
    }
}

#[test]
fn keypoints_match_reference() {
    let ctx = ctx();
    let arrays = random_model(2);
    let model = ManoModel::new(&ctx, arrays.clone()).unwrap();
    let batch = 7;
    let b = random_batch(batch, 20);
    let pose = Tensor::from_slice(&ctx, &b.pose, &[batch, POSE_DIM]).unwrap();
    let betas = Tensor::from_slice(&ctx, &b.betas, &[batch, NUM_BETAS]).unwrap();
    let trans = Tensor::from_slice(&ctx, &b.trans, &[batch, 3]).unwrap();
    let out = model.forward(&pose, &betas, &trans).unwrap();
    let (rv, rj) = reference::lbs(
        &reference_model(&arrays),
        &b.pose,
        &b.betas,
        &b.trans,
        batch,
    );
    for tips in [MANO_FINGERTIPS, [0, 1, 2, 776, 777]] {
        let got = keypoints21(&out.vertices, &out.joints, &tips).unwrap();
        assert_eq!(got.shape(), &[batch, 21, 3]);
        let tips_usize = tips.map(|t| t as usize);
        let want = reference::keypoints21(&rv, &rj, batch, NUM_VERTS, &tips_usize);
        assert_close(
            &format!("keypoints21 {tips:?}"),
            &got.to_vec().unwrap(),
            &want,
            ATOL,
            RTOL,
        );
    }
}

/// J_regressor·v_template in f64, straight from the arrays.
fn rest_joints(m: &ManoArrays) -> Vec<f32> {
    let mut out = vec![0.0; NUM_JOINTS * 3];
    for j in 0..NUM_JOINTS {
        for c in 0..3 {
            out[j * 3 + c] = (0..NUM_VERTS)
                .map(|v| m.j_regressor[j * NUM_VERTS + v] as f64 * m.v_template[v * 3 + c] as f64)
                .sum::<f64>() as f32;
        }
    }
    out
}

#[test]
fn zero_pose_and_betas_give_the_template() {
    let ctx = ctx();
    let arrays = random_model(3);
    let model = ManoModel::new(&ctx, arrays.clone()).unwrap();
    let batch = 3;
    let zeros = Batch {
        pose: vec![0.0; batch * POSE_DIM],
        betas: vec![0.0; batch * NUM_BETAS],
        trans: vec![0.0; batch * 3],
    };
    let (v, j) = run(&model, &zeros);
    let want_v: Vec<f32> = arrays.v_template.repeat(batch);
    let want_j: Vec<f32> = rest_joints(&arrays).repeat(batch);
    assert_close("rest vertices", &v, &want_v, EXACT_ATOL, 0.0);
    assert_close("rest joints", &j, &want_j, EXACT_ATOL, 0.0);
    assert_close(
        "host j_template",
        &model.j_template,
        &want_j[..48],
        1e-7,
        0.0,
    );
}

/// Rotates p about the centre c by the rows of r.
fn rotate_about(r: [[f32; 3]; 3], c: &[f32], p: &[f32]) -> [f32; 3] {
    let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = c[i] + r[i][0] * d[0] + r[i][1] * d[1] + r[i][2] * d[2];
    }
    out
}

#[test]
fn global_rotation_turns_the_rest_mesh_about_joint_0() {
    let ctx = ctx();
    let arrays = random_model(4);
    let model = ManoModel::new(&ctx, arrays.clone()).unwrap();
    let rest_j = rest_joints(&arrays);
    let root = &rest_j[..3];
    let (c, s) = (0.6f32.cos(), 0.6f32.sin());
    // A quarter turn about x, and 0.6 rad about z, written out by hand.
    let cases = [
        (
            [FRAC_PI_2, 0.0, 0.0],
            [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
        ),
        (
            [0.0, 0.0, 0.6],
            [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
        ),
    ];
    for (axis_angle, r) in cases {
        let mut pose = vec![0.0; POSE_DIM];
        pose[..3].copy_from_slice(&axis_angle);
        let b = Batch {
            pose,
            betas: vec![0.0; NUM_BETAS],
            trans: vec![0.0; 3],
        };
        let (v, j) = run(&model, &b);
        let want_v: Vec<f32> = arrays
            .v_template
            .chunks(3)
            .flat_map(|p| rotate_about(r, root, p))
            .collect();
        let want_j: Vec<f32> = rest_j
            .chunks(3)
            .flat_map(|p| rotate_about(r, root, p))
            .collect();
        assert_close(
            &format!("rotated vertices {axis_angle:?}"),
            &v,
            &want_v,
            EXACT_ATOL,
            0.0,
        );
        assert_close(
            &format!("rotated joints {axis_angle:?}"),
            &j,
            &want_j,
            EXACT_ATOL,
            0.0,
        );
    }
}

#[test]
fn trans_shifts_vertices_and_joints() {
    let ctx = ctx();
    let model = ManoModel::new(&ctx, random_model(5)).unwrap();
    let batch = 4;
    let mut b = random_batch(batch, 50);
    let moved = run(&model, &b);
    b.trans = vec![0.0; batch * 3];
    let still = run(&model, &b);
    let t = random_batch(batch, 50).trans;
    let shift = |x: &[f32], per: usize| -> Vec<f32> {
        x.iter()
            .enumerate()
            .map(|(i, &v)| v + t[(i / (per * 3)) * 3 + i % 3])
            .collect()
    };
    assert_close(
        "shifted vertices",
        &moved.0,
        &shift(&still.0, NUM_VERTS),
        EXACT_ATOL,
        0.0,
    );
    assert_close(
        "shifted joints",
        &moved.1,
        &shift(&still.1, NUM_JOINTS),
        EXACT_ATOL,
        0.0,
    );
}

#[test]
fn empty_batch_gives_empty_outputs() {
    let ctx = ctx();
    let model = ManoModel::new(&ctx, random_model(6)).unwrap();
    let pose = Tensor::zeros(&ctx, &[0, POSE_DIM]);
    let betas = Tensor::zeros(&ctx, &[0, NUM_BETAS]);
    let trans = Tensor::zeros(&ctx, &[0, 3]);
    let out = lbs(&model, &pose, &betas, &trans).unwrap();
    assert_eq!(out.vertices.shape(), &[0, NUM_VERTS, 3]);
    let kp = keypoints21(&out.vertices, &out.joints, &MANO_FINGERTIPS).unwrap();
    assert_eq!(kp.shape(), &[0, 21, 3]);
}

#[track_caller]
fn expect_err<T>(r: latentact::Result<T>, needles: &[&str]) {
    let msg = match r {
        Ok(_) => panic!("expected an error mentioning {needles:?}"),
        Err(e) => e.to_string(),
    };
    for n in needles {
        assert!(msg.contains(n), "error {msg:?} should mention {n:?}");
    }
}

#[test]
fn bad_inputs_give_errors_naming_the_shapes() {
    let ctx = ctx();
    let model = ManoModel::new(&ctx, random_model(7)).unwrap();
    let pose = Tensor::zeros(&ctx, &[2, POSE_DIM]);
    let betas = Tensor::zeros(&ctx, &[2, NUM_BETAS]);
    let trans = Tensor::zeros(&ctx, &[2, 3]);
    expect_err(
        lbs(&model, &Tensor::zeros(&ctx, &[2, 45]), &betas, &trans),
        &["pose [2, 45]", "[B, 48]"],
    );
    expect_err(
        lbs(&model, &pose, &Tensor::zeros(&ctx, &[3, NUM_BETAS]), &trans),
        &["betas [3, 10]", "B = 2"],
    );
    let trans_u32 = Tensor::from_u32(&ctx, &[0; 6], &[2, 3]).unwrap();
    expect_err(lbs(&model, &pose, &betas, &trans_u32), &["trans", "U32"]);
    let out = lbs(&model, &pose, &betas, &trans).unwrap();
    expect_err(
        keypoints21(&out.vertices, &out.joints, &[0, 1, 2, 3, 778]),
        &["fingertip vertex 778", "778 vertices"],
    );
    expect_err(
        keypoints21(&out.joints, &out.vertices, &MANO_FINGERTIPS),
        &["[2, 16, 3]", "[2, 778, 3]"],
    );

    let mut short = random_model(8);
    short.posedirs.pop();
    expect_err(ManoModel::new(&ctx, short), &["posedirs", "[778, 3, 135]"]);
    let mut loop_tree = random_model(8);
    loop_tree.parents[3] = 5;
    expect_err(
        ManoModel::new(&ctx, loop_tree),
        &["joint 3 has parent 5", "kintree_parents"],
    );
}

#[test]
fn arrays_from_named_tensors() {
    let arrays = random_model(9);
    let f = |shape: &[usize], data: &Vec<f32>| HostTensor::F32 {
        shape: shape.to_vec(),
        data: data.clone(),
    };
    let mut named = BTreeMap::new();
    named.insert("v_template".into(), f(&[778, 3], &arrays.v_template));
    named.insert("shapedirs".into(), f(&[778, 3, 10], &arrays.shapedirs));
    named.insert("posedirs".into(), f(&[778, 3, 135], &arrays.posedirs));
    named.insert("J_regressor".into(), f(&[16, 778], &arrays.j_regressor));
    named.insert("weights".into(), f(&[778, 16], &arrays.weights));
    // MANO's kintree_table stores the root's parent as u32::MAX.
    let parents: Vec<u32> = MANO_PARENTS.iter().map(|&p| p as u32).collect();
    named.insert(
        "kintree_parents".into(),
        HostTensor::U32 {
            shape: vec![16],
            data: parents,
        },
    );
    assert_eq!(ManoArrays::from_named(&named).unwrap(), arrays);
    named.insert("weights".into(), f(&[16, 778], &arrays.weights));
    expect_err(
        ManoArrays::from_named(&named),
        &["weights", "[16, 778]", "[778, 16]"],
    );
    named.remove("weights");
    expect_err(ManoArrays::from_named(&named), &["\"weights\" is missing"]);
}

/// The `kernel run lbs` entry, driven through the registry as the CLI does.
#[test]
fn cli_op_runs_through_the_registry() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let arrays = random_model(10);
    let batch = 3;
    let b = random_batch(batch, 60);
    let t = |data: &[f32], shape: &[usize]| Tensor::from_slice(&ctx, data, shape).unwrap();
    let parents: Vec<u32> = arrays.parents.iter().map(|&p| p as u32).collect();
    let mut tensors = BTreeMap::new();
    for (k, v) in [
        ("pose", t(&b.pose, &[batch, POSE_DIM])),
        ("betas", t(&b.betas, &[batch, NUM_BETAS])),
        ("trans", t(&b.trans, &[batch, 3])),
        ("v_template", t(&arrays.v_template, &[778, 3])),
        ("shapedirs", t(&arrays.shapedirs, &[778, 3, 10])),
        ("posedirs", t(&arrays.posedirs, &[778, 3, 135])),
        ("J_regressor", t(&arrays.j_regressor, &[16, 778])),
        ("weights", t(&arrays.weights, &[778, 16])),
        (
            "kintree_parents",
            Tensor::from_u32(&ctx, &parents, &[16]).unwrap(),
        ),
    ] {
        tensors.insert(k.to_string(), v);
    }
    let op = find("lbs").expect("lbs is registered");
    let (rv, rj) = reference::lbs(
        &reference_model(&arrays),
        &b.pose,
        &b.betas,
        &b.trans,
        batch,
    );
    for tips in [None, Some([10u32, 20, 30, 40, 50])] {
        let mut inputs = Inputs {
            ctx: ctx.clone(),
            tensors: tensors.clone(),
        };
        if let Some(tips) = tips {
            let tt = Tensor::from_u32(&ctx, &tips, &[5]).unwrap();
            inputs.tensors.insert("fingertips".into(), tt);
        }
        let outs: BTreeMap<String, Tensor> = (op.run)(&inputs, &Attrs::default())
            .unwrap()
            .into_iter()
            .collect();
        let get = |k: &str| outs[k].to_vec().unwrap();
        assert_close("cli vertices", &get("vertices"), &rv, ATOL, RTOL);
        assert_close("cli joints", &get("joints"), &rj, ATOL, RTOL);
        let tips = tips.unwrap_or(MANO_FINGERTIPS).map(|v| v as usize);
        let want = reference::keypoints21(&rv, &rj, batch, NUM_VERTS, &tips);
        assert_close("cli keypoints21", &get("keypoints21"), &want, ATOL, RTOL);
    }
    tensors.remove("posedirs");
    let inputs = Inputs { ctx, tensors };
    expect_err((op.run)(&inputs, &Attrs::default()), &["posedirs"]);
}
