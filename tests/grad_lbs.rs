//! MANO skinning gradients: the f64 reference backward against central
//! finite differences of an f64 forward (which itself is checked against the
//! reference forward), the device backward against the reference backward,
//! the keypoint gather's backward, the tape wiring, and a small pose fit.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::autograd::lbs::{
    keypoints21, keypoints21_backward, lbs_backward, lbs_backward_with, mano_lbs, ManoGradModel,
};
use latentact::autograd::{elementwise as ag, loss, reduce, Tape, Var};
use latentact::ops::lbs::{
    ManoArrays, ManoModel, SkinKernel, MANO_FINGERTIPS, MANO_PARENTS, NUM_BETAS, NUM_JOINTS,
    NUM_VERTS, POSE_DIM,
};
use latentact::optim::adamw::{AdamW, AdamWConfig, ParamGrad};
use latentact::Tensor;
use latentact_reference::lbs::{self as reference, Model};
use latentact_reference::lbs_backward as rb;

/// Device vs reference: atol is this times the largest |reference gradient|
/// of the tensor (f32 sums over 778 vertices and a 16-joint chain), plus rtol.
/// On lavapipe the worst error is under 3e-7 of the scale.
const ATOL_SCALE: f32 = 2e-5;
const RTOL: f32 = 1e-4;

/// Deterministic integers for picking vertices and joints.
fn picks(n: usize, modulo: usize, seed: u64) -> Vec<usize> {
    rand_vec(n, seed)
        .iter()
        .map(|v| (((v + 1.0) * 0.5 * modulo as f32) as usize).min(modulo - 1))
        .collect()
}

/// A random but valid model of any size: vertices within 0.1 m, regressor
/// rows averaging 8 vertices, 3 positive weights per vertex summing to 1.
struct Arrays {
    v_template: Vec<f32>,
    shapedirs: Vec<f32>,
    posedirs: Vec<f32>,
    j_regressor: Vec<f32>,
    weights: Vec<f32>,
    parents: Vec<i64>,
    num_betas: usize,
}

fn random_arrays(nv: usize, parents: &[i64], ns: usize, seed: u64) -> Arrays {
    let nj = parents.len();
    let scale = |v: Vec<f32>, s: f32| v.into_iter().map(|x| x * s).collect::<Vec<f32>>();
    let mut j_regressor = vec![0.0; nj * nv];
    for (i, v) in picks(nj * 8, nv, seed + 3).iter().enumerate() {
        j_regressor[(i / 8) * nv + v] += 0.125;
    }
    let mut weights = vec![0.0f32; nv * nj];
    let joints = picks(nv * 3, nj, seed + 4);
    let w = rand_vec(nv * 3, seed + 5);
    for v in 0..nv {
        let raw: Vec<f32> = (0..3).map(|k| w[v * 3 + k].abs() + 0.1).collect();
        let total: f32 = raw.iter().sum();
        for k in 0..3 {
            weights[v * nj + joints[v * 3 + k]] += raw[k] / total;
        }
    }
    Arrays {
        v_template: scale(rand_vec(nv * 3, seed), 0.1),
        shapedirs: scale(rand_vec(nv * 3 * ns, seed + 1), 0.01),
        posedirs: scale(rand_vec(nv * 3 * 9 * (nj - 1), seed + 2), 0.01),
        j_regressor,
        weights,
        parents: parents.to_vec(),
        num_betas: ns,
    }
}

fn mano_arrays(seed: u64) -> Arrays {
    random_arrays(NUM_VERTS, &MANO_PARENTS, NUM_BETAS, seed)
}

fn reference_model(a: &Arrays) -> Model<'_> {
    Model {
        v_template: &a.v_template,
        shapedirs: &a.shapedirs,
        posedirs: &a.posedirs,
        j_regressor: &a.j_regressor,
        weights: &a.weights,
        parents: &a.parents,
        num_betas: a.num_betas,
    }
}

fn device_model(a: &Arrays) -> ManoGradModel {
    let arrays = ManoArrays {
        v_template: a.v_template.clone(),
        shapedirs: a.shapedirs.clone(),
        posedirs: a.posedirs.clone(),
        j_regressor: a.j_regressor.clone(),
        weights: a.weights.clone(),
        parents: a.parents.clone(),
    };
    let ctx = ctx();
    let model = ManoModel::new(&ctx, arrays).unwrap();
    ManoGradModel::new(&ctx, model.into()).unwrap()
}

/// Poses of several kinds: moderate (components in ±1), large (±3: angles up
/// to ~5 rad, past π), tiny (|θ| ~ 1e-4) and exactly zero for some joints.
fn poses(kind: &str, batch: usize, nj: usize, seed: u64) -> Vec<f32> {
    let r = rand_vec(batch * 3 * nj, seed);
    match kind {
        "moderate" => r,
        "large" => r.iter().map(|v| v * 3.0).collect(),
        "tiny" => r.iter().map(|v| v * 1e-4).collect(),
        "some_zero" => r
            .iter()
            .enumerate()
            .map(|(i, v)| if (i / 3) % 3 == 0 { 0.0 } else { *v })
            .collect(),
        _ => unreachable!(),
    }
}

fn wide(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v as f64).collect()
}

#[test]
fn f64_forward_matches_the_reference_forward() {
    let a = mano_arrays(1);
    let m = reference_model(&a);
    let batch = 3;
    let pose = poses("large", batch, NUM_JOINTS, 2);
    let betas = rand_vec(batch * NUM_BETAS, 3);
    let trans = rand_vec(batch * 3, 4);
    let (v, j) = reference::lbs(&m, &pose, &betas, &trans, batch);
    let (v64, j64) = rb::lbs_f64(&m, &wide(&pose), &wide(&betas), &wide(&trans), batch);
    let narrow = |x: Vec<f64>| x.into_iter().map(|v| v as f32).collect::<Vec<f32>>();
    assert_close("f64 vertices", &narrow(v64), &v, 1e-6, 0.0);
    assert_close("f64 joints", &narrow(j64), &j, 1e-6, 0.0);
}

/// Central differences of L = Σ dV·V + Σ dJ·J over every pose, beta and
/// trans entry, against the reference backward.
fn check_against_finite_differences(a: &Arrays, batch: usize, kind: &str, seed: u64) {
    let m = reference_model(a);
    let (nv, nj, ns) = (a.v_template.len() / 3, a.parents.len(), a.num_betas);
    let pose = wide(&poses(kind, batch, nj, seed));
    let betas: Vec<f64> = wide(&rand_vec(batch * ns, seed + 1))
        .iter()
        .map(|v| v * 2.0)
        .collect();
    let trans = wide(&rand_vec(batch * 3, seed + 2));
    let dv = wide(&rand_vec(batch * nv * 3, seed + 3));
    let dj = wide(&rand_vec(batch * nj * 3, seed + 4));
    let loss = |p: &[f64], b: &[f64], t: &[f64]| -> f64 {
        let (v, j) = rb::lbs_f64(&m, p, b, t, batch);
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
        dot(&v, &dv) + dot(&j, &dj)
    };
    let g = rb::lbs_backward_f64(&m, &pose, &betas, batch, Some(&dv), Some(&dj));
    let h = 1e-6;
    let central = |which: usize, i: usize| -> f64 {
        let mut args = [pose.clone(), betas.clone(), trans.clone()];
        args[which][i] += h;
        let up = loss(&args[0], &args[1], &args[2]);
        args[which][i] -= 2.0 * h;
        let down = loss(&args[0], &args[1], &args[2]);
        (up - down) / (2.0 * h)
    };
    for (which, name, analytic) in [
        (0, "pose", &g.pose),
        (1, "betas", &g.betas),
        (2, "trans", &g.trans),
    ] {
        let scale = analytic.iter().fold(1.0f64, |s, v| s.max(v.abs()));
        for (i, &an) in analytic.iter().enumerate() {
            let fd = central(which, i);
            assert!(
                (fd - an).abs() <= 1e-7 * scale + 1e-6 * an.abs(),
                "{kind} {name}[{i}] (V={nv} J={nj} B={batch}): backward {an} vs finite difference {fd}"
            );
        }
    }
}

#[test]
fn reference_backward_matches_finite_differences_at_mano_sizes() {
    let a = mano_arrays(5);
    for (i, kind) in ["moderate", "large", "tiny", "some_zero"]
        .iter()
        .enumerate()
    {
        check_against_finite_differences(&a, 2, kind, 10 + i as u64);
    }
}

#[test]
fn reference_backward_matches_finite_differences_on_a_small_tree() {
    // Two branches off the root, one of depth 3, and 3 shape coefficients.
    let a = random_arrays(40, &[-1, 0, 1, 2, 0, 4], 3, 7);
    for (i, kind) in ["moderate", "large", "tiny"].iter().enumerate() {
        check_against_finite_differences(&a, 3, kind, 20 + i as u64);
    }
}

struct Inputs {
    pose: Vec<f32>,
    betas: Vec<f32>,
    trans: Vec<f32>,
    d_verts: Vec<f32>,
    d_joints: Vec<f32>,
}

fn random_inputs(batch: usize, kind: &str, seed: u64) -> Inputs {
    Inputs {
        pose: poses(kind, batch, NUM_JOINTS, seed),
        betas: rand_vec(batch * NUM_BETAS, seed + 1)
            .iter()
            .map(|v| v * 2.0)
            .collect(),
        trans: rand_vec(batch * 3, seed + 2),
        d_verts: rand_vec(batch * NUM_VERTS * 3, seed + 3),
        d_joints: rand_vec(batch * NUM_JOINTS * 3, seed + 4),
    }
}

#[track_caller]
fn assert_grad(what: &str, got: &Tensor, want: &[f32]) {
    let scale = want.iter().fold(0.0f32, |s, v| s.max(v.abs()));
    assert_close(what, &got.to_vec().unwrap(), want, ATOL_SCALE * scale, RTOL);
}

#[test]
fn device_backward_matches_reference() {
    let ctx = ctx();
    let a = mano_arrays(30);
    let model = device_model(&a);
    let m = reference_model(&a);
    for (batch, kind) in [
        (1usize, "moderate"),
        (7, "large"),
        (7, "tiny"),
        (64, "moderate"),
    ] {
        let x = random_inputs(batch, kind, 40 + batch as u64);
        let t = |data: &[f32], shape: &[usize]| Tensor::from_slice(&ctx, data, shape).unwrap();
        let pose = t(&x.pose, &[batch, POSE_DIM]);
        let betas = t(&x.betas, &[batch, NUM_BETAS]);
        let dv = t(&x.d_verts, &[batch, NUM_VERTS, 3]);
        let dj = t(&x.d_joints, &[batch, NUM_JOINTS, 3]);
        let cases: [(&str, Option<&Tensor>, Option<&Tensor>); 3] = [
            ("vertices+joints", Some(&dv), Some(&dj)),
            ("vertices", Some(&dv), None),
            ("joints", None, Some(&dj)),
        ];
        for (which, dv_t, dj_t) in cases {
            let want = rb::lbs_backward(
                &m,
                &x.pose,
                &x.betas,
                batch,
                dv_t.map(|_| &x.d_verts[..]),
                dj_t.map(|_| &x.d_joints[..]),
            );
            for kernel in [SkinKernel::PerVertex, SkinKernel::Blocked] {
                let got = lbs_backward_with(&model, &pose, &betas, dv_t, dj_t, kernel).unwrap();
                let what = format!("B={batch} {kind} d {which} {kernel:?}");
                assert_grad(&format!("dpose {what}"), &got.pose, &want.pose);
                assert_grad(&format!("dbetas {what}"), &got.betas, &want.betas);
                assert_grad(&format!("dtrans {what}"), &got.trans, &want.trans);
            }
        }
    }
}

#[test]
fn keypoints_backward_matches_reference() {
    let ctx = ctx();
    let batch = 5;
    let d_kp = rand_vec(batch * 63, 50);
    let dk = Tensor::from_slice(&ctx, &d_kp, &[batch, 21, 3]).unwrap();
    // The official tips, and one vertex used by all five (gradients sum).
    for tips in [MANO_FINGERTIPS, [3, 3, 3, 3, 3], [0, 1, 2, 776, 777]] {
        let (dv, dj) = keypoints21_backward(&dk, NUM_VERTS, &tips).unwrap();
        let (rv, rj) = rb::keypoints21_backward(&d_kp, batch, NUM_VERTS, &tips.map(|t| t as usize));
        assert_close(
            &format!("d vertices {tips:?}"),
            &dv.to_vec().unwrap(),
            &rv,
            1e-6,
            0.0,
        );
        assert_close(
            &format!("d joints {tips:?}"),
            &dj.to_vec().unwrap(),
            &rj,
            0.0,
            0.0,
        );
    }
}

/// Σ out·g as a tape scalar.
fn weighted_sum(out: &Var, g: &[f32]) -> Var {
    let gc = out
        .tape()
        .constant(Tensor::from_slice(out.value.ctx(), g, out.shape()).unwrap());
    reduce::sum_all(&ag::mul(out, &gc).unwrap()).unwrap()
}

/// mano_lbs and keypoints21 on the tape: an MSE on keypoints plus a weighted
/// sum of the vertices reaches pose, betas and trans as the reference chain
/// (MSE gradient → keypoint gather backward + dV → skinning backward) says.
#[test]
fn tape_gradients_match_the_reference_chain() {
    let ctx = ctx();
    let a = mano_arrays(60);
    let model = device_model(&a);
    let m = reference_model(&a);
    let batch = 3;
    let x = random_inputs(batch, "moderate", 61);
    let target = rand_vec(batch * 63, 62)
        .iter()
        .map(|v| v * 0.1)
        .collect::<Vec<f32>>();
    let tape = Tape::new();
    let leaf = |d: &[f32], s: &[usize]| tape.leaf(Tensor::from_slice(&ctx, d, s).unwrap());
    let pose = leaf(&x.pose, &[batch, POSE_DIM]);
    let betas = leaf(&x.betas, &[batch, NUM_BETAS]);
    let trans = leaf(&x.trans, &[batch, 3]);
    let (verts, joints) = mano_lbs(&model, &pose, &betas, &trans).unwrap();
    let kp = keypoints21(&verts, &joints, &MANO_FINGERTIPS).unwrap();
    let target_t = Tensor::from_slice(&ctx, &target, &[batch, 21, 3]).unwrap();
    let total = ag::add(
        &loss::mse(&kp, &target_t).unwrap(),
        &weighted_sum(&verts, &x.d_verts),
    )
    .unwrap();
    let grads = tape.backward(&total).unwrap();

    let (rv, rj) = reference::lbs(&m, &x.pose, &x.betas, &x.trans, batch);
    let tips = MANO_FINGERTIPS.map(|t| t as usize);
    let rkp = reference::keypoints21(&rv, &rj, batch, NUM_VERTS, &tips);
    let d_kp: Vec<f32> = rkp
        .iter()
        .zip(&target)
        .map(|(k, t)| 2.0 * (k - t) / (batch * 63) as f32)
        .collect();
    let (mut dv, dj) = rb::keypoints21_backward(&d_kp, batch, NUM_VERTS, &tips);
    for (d, g) in dv.iter_mut().zip(&x.d_verts) {
        *d += g;
    }
    let want = rb::lbs_backward(&m, &x.pose, &x.betas, batch, Some(&dv), Some(&dj));
    assert_grad("tape dpose", grads.get(&pose).unwrap(), &want.pose);
    assert_grad("tape dbetas", grads.get(&betas).unwrap(), &want.betas);
    assert_grad("tape dtrans", grads.get(&trans).unwrap(), &want.trans);

    // Joints alone, with betas and trans constants: only pose gets a gradient.
    let tape = Tape::new();
    let pose = tape.leaf(Tensor::from_slice(&ctx, &x.pose, &[batch, POSE_DIM]).unwrap());
    let betas = tape.constant(Tensor::from_slice(&ctx, &x.betas, &[batch, NUM_BETAS]).unwrap());
    let trans = tape.constant(Tensor::from_slice(&ctx, &x.trans, &[batch, 3]).unwrap());
    let (_, joints) = mano_lbs(&model, &pose, &betas, &trans).unwrap();
    let grads = tape.backward(&weighted_sum(&joints, &x.d_joints)).unwrap();
    let want = rb::lbs_backward(&m, &x.pose, &x.betas, batch, None, Some(&x.d_joints));
    assert_grad("joints-only dpose", grads.get(&pose).unwrap(), &want.pose);
    assert!(grads.get(&betas).is_none() && grads.get(&trans).is_none());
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
fn bad_gradient_shapes_give_errors_naming_them() {
    let ctx = ctx();
    let model = device_model(&mano_arrays(70));
    let pose = Tensor::zeros(&ctx, &[2, POSE_DIM]);
    let betas = Tensor::zeros(&ctx, &[2, NUM_BETAS]);
    let dv = Tensor::zeros(&ctx, &[2, 777, 3]);
    expect_err(
        lbs_backward(&model, &pose, &betas, Some(&dv), None),
        &["d_vertices [2, 777, 3]", "[2, 778, 3]"],
    );
    let dj = Tensor::zeros(&ctx, &[3, NUM_JOINTS, 3]);
    expect_err(
        lbs_backward(&model, &pose, &betas, None, Some(&dj)),
        &["d_joints [3, 16, 3]", "B = 2"],
    );
    let dj = Tensor::zeros(&ctx, &[2, NUM_JOINTS, 3]);
    let betas9 = Tensor::zeros(&ctx, &[2, 9]);
    expect_err(
        lbs_backward(&model, &pose, &betas9, None, Some(&dj)),
        &["betas [2, 9]", "[2, 10]"],
    );
    let dk = Tensor::zeros(&ctx, &[2, 21, 3]);
    expect_err(
        keypoints21_backward(&dk, NUM_VERTS, &[0, 1, 2, 3, 778]),
        &["fingertip vertex 778", "778 vertices"],
    );
    let dk20 = Tensor::zeros(&ctx, &[2, 20, 3]);
    expect_err(
        keypoints21_backward(&dk20, NUM_VERTS, &MANO_FINGERTIPS),
        &["[2, 20, 3]", "[B, 21, 3]"],
    );
}

#[test]
fn empty_batch_gives_empty_gradients() {
    let ctx = ctx();
    let model = device_model(&mano_arrays(71));
    let pose = Tensor::zeros(&ctx, &[0, POSE_DIM]);
    let betas = Tensor::zeros(&ctx, &[0, NUM_BETAS]);
    let dv = Tensor::zeros(&ctx, &[0, NUM_VERTS, 3]);
    let g = lbs_backward(&model, &pose, &betas, Some(&dv), None).unwrap();
    assert_eq!(g.pose.shape(), &[0, POSE_DIM]);
    assert_eq!(g.betas.shape(), &[0, NUM_BETAS]);
    assert_eq!(g.trans.shape(), &[0, 3]);
}

/// Fits the pose of one hand to another hand's 21 keypoints with AdamW on
/// the tape's gradients: the keypoint RMS error must fall 10x in 60 steps (it falls ~33x here).
#[test]
fn pose_fit_to_keypoints_converges() {
    let ctx = ctx();
    let a = mano_arrays(80);
    let model = device_model(&a);
    let m = reference_model(&a);
    let goal_pose: Vec<f32> = rand_vec(POSE_DIM, 81).iter().map(|v| v * 0.5).collect();
    let betas_host = vec![0.0; NUM_BETAS];
    let (gv, gj) = reference::lbs(&m, &goal_pose, &betas_host, &[0.0; 3], 1);
    let tips = MANO_FINGERTIPS.map(|t| t as usize);
    let goal = reference::keypoints21(&gv, &gj, 1, NUM_VERTS, &tips);
    let goal_t = Tensor::from_slice(&ctx, &goal, &[1, 21, 3]).unwrap();
    let pose = Tensor::zeros(&ctx, &[1, POSE_DIM]);
    let betas = Tensor::zeros(&ctx, &[1, NUM_BETAS]);
    let trans = Tensor::zeros(&ctx, &[1, 3]);
    let lr = 0.1;
    let mut opt = AdamW::new(AdamWConfig {
        lr,
        ..AdamWConfig::default()
    });
    let mut errors = Vec::new();
    for _ in 0..60 {
        let tape = Tape::new();
        let p = tape.leaf(pose.clone());
        let (v, j) = mano_lbs(
            &model,
            &p,
            &tape.constant(betas.clone()),
            &tape.constant(trans.clone()),
        )
        .unwrap();
        let kp = keypoints21(&v, &j, &MANO_FINGERTIPS).unwrap();
        let l = loss::mse(&kp, &goal_t).unwrap();
        errors.push(l.value.item().unwrap().sqrt());
        let grads = tape.backward(&l).unwrap();
        let g = grads.get(&p).unwrap();
        opt.update(
            &[ParamGrad {
                name: "pose",
                value: &pose,
                grad: g,
            }],
            lr,
        )
        .unwrap();
    }
    let (first, last) = (errors[0], *errors.last().unwrap());
    assert!(
        last < first / 10.0,
        "keypoint RMS error went from {first} to {last} m: {errors:?}"
    );
}
