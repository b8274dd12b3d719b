//! Metrics (SPEC §6): the 3×3 SVD, Umeyama alignment on known similarity
//! transforms, MPJPE / PA-MPJPE and contact counts on the device against the
//! f64 reference (which aligns by Horn's quaternion method, not by SVD), and
//! F1 on hand-computed cases.

mod common;

use common::{ctx, rand_vec};
use latentact::metrics::svd3::{det3, svd3, Mat3};
use latentact::metrics::{
    contact_counts, contact_counts_host, fit_similarity, pack_contacts, pose_errors,
    pose_errors_host, upload_contacts, ContactCounts, ContactLabels, ContactMetrics, ContactScores,
    MetricsSummary, PoseMetrics,
};
use latentact::Tensor;
use latentact_reference::metrics as reference;

/// Recovery of a known similarity from exact correspondences (f64 host).
const RECOVERY_TOL: f64 = 1e-5;
/// Device errors in cm against the f64 reference: f32 sums of ≤ 630
/// distances of ~10 cm, and f32 moments feeding the alignment.
const POSE_ATOL_CM: f64 = 2e-3;
const POSE_RTOL: f64 = 1e-4;
/// The host path is f64 end to end.
const HOST_ATOL_CM: f64 = 1e-9;

fn rodrigues(axis: [f64; 3], angle: f64) -> Mat3 {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let k = axis.map(|x| x / n);
    let (s, c) = angle.sin_cos();
    let mut r = [[0.0; 3]; 3];
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    for a in 0..3 {
        for b in 0..3 {
            let kk: f64 = (0..3).map(|m| kx[a][m] * kx[m][b]).sum();
            r[a][b] = (a == b) as i32 as f64 + s * kx[a][b] + (1.0 - c) * kk;
        }
    }
    r
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn transform(m: &Mat3, s: f64, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|a| s * (m[a][0] * p[0] + m[a][1] * p[1] + m[a][2] * p[2]) + t[a])
}

/// A hand-sized random point cloud (±10 cm around a point 40 cm away).
fn cloud(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let r = rand_vec(3 * n, seed);
    (0..n)
        .map(|i| {
            [
                0.1 * r[3 * i] as f64 + 0.05,
                0.1 * r[3 * i + 1] as f64 - 0.02,
                0.1 * r[3 * i + 2] as f64 + 0.4,
            ]
        })
        .collect()
}

fn max_abs_diff(a: &Mat3, b: &Mat3) -> f64 {
    let mut m = 0.0f64;
    for i in 0..3 {
        for j in 0..3 {
            m = m.max((a[i][j] - b[i][j]).abs());
        }
    }
    m
}

// ---- 3×3 SVD ------------------------------------------------------------------

fn check_svd(a: Mat3) {
    let s = svd3(&a);
    for m in [&s.u, &s.v] {
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..3).map(|k| m[k][i] * m[k][j]).sum();
                let want = (i == j) as i32 as f64;
                assert!((d - want).abs() < 1e-12, "{a:?}: not orthogonal {s:?}");
            }
        }
    }
    assert!(
        s.sigma[0] >= s.sigma[1] && s.sigma[1] >= s.sigma[2] && s.sigma[2] >= 0.0,
        "{a:?}: singular values not sorted/non-negative {:?}",
        s.sigma
    );
    let scale = a.iter().flatten().fold(1e-300f64, |m, &x| m.max(x.abs()));
    for i in 0..3 {
        for j in 0..3 {
            let r: f64 = (0..3).map(|k| s.u[i][k] * s.sigma[k] * s.v[j][k]).sum();
            assert!(
                (r - a[i][j]).abs() <= 1e-13 * scale,
                "{a:?}: U D Vᵀ = {r} at ({i},{j})"
            );
        }
    }
}

#[test]
fn svd3_reconstructs_general_degenerate_and_scaled_matrices() {
    let cases: Vec<Mat3> = vec![
        [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]],
        // Rank 2, rank 1, zero.
        [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]],
        [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [3.0, 6.0, 9.0]],
        [[0.0; 3]; 3],
        // Repeated singular values, a permutation (det −1), tiny and huge.
        [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]],
        [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        [[1e-9, 3e-9, 0.0], [0.0, 2e-9, 1e-9], [4e-9, 0.0, 1e-9]],
        [[1e9, 3e9, 0.0], [0.0, 2e9, 1e9], [4e9, 0.0, 1e9]],
        [[3.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 0.0, 1.0]],
        // Nearly rank 2.
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1e-14]],
    ];
    for a in cases {
        check_svd(a);
    }
    for seed in 0..200 {
        let r = rand_vec(9, seed + 1000);
        check_svd([0, 1, 2].map(|i| [0, 1, 2].map(|j| r[3 * i + j] as f64)));
    }
    let s = svd3(&[[3.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 0.0, 1.0]]);
    assert_eq!(s.sigma.map(|x| (x * 1e12).round() / 1e12), [5.0, 3.0, 1.0]);
    let s = svd3(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [3.0, 6.0, 9.0]]);
    assert!((s.sigma[0] - 14.0).abs() < 1e-12 && s.sigma[1] < 1e-12);
}

// ---- Umeyama ------------------------------------------------------------------

#[test]
fn umeyama_recovers_known_similarity_transforms() {
    // Angles include 0, tiny, and the near-180° cases where quaternion and
    // axis-angle routes lose precision.
    let angles = [
        0.0,
        1e-7,
        0.3,
        1.0,
        2.0,
        3.0,
        std::f64::consts::PI - 1e-6,
        std::f64::consts::PI,
    ];
    let mut case = 0u64;
    for &angle in &angles {
        for k in 0..6 {
            case += 1;
            let r = rand_vec(7, case * 13);
            let axis = [r[0] as f64, r[1] as f64, r[2] as f64 + 0.01];
            let scale = 0.5 + 1.5 * (r[3] as f64 + 1.0) / 2.0;
            let t = [r[4] as f64, r[5] as f64 * 0.5, r[6] as f64 * 2.0];
            let rot = rodrigues(axis, angle);
            let src = cloud(21 * (1 + k), case);
            let dst: Vec<_> = src.iter().map(|&p| transform(&rot, scale, t, p)).collect();
            let fit = fit_similarity(&src, &dst);
            let what = format!("angle {angle} scale {scale} t {t:?}");
            assert!(
                max_abs_diff(&fit.rotation, &rot) < RECOVERY_TOL,
                "{what}: rotation {:?} want {rot:?}",
                fit.rotation
            );
            assert!(
                (fit.scale - scale).abs() < RECOVERY_TOL,
                "{what}: scale {}",
                fit.scale
            );
            for (a, &ta) in t.iter().enumerate() {
                assert!(
                    (fit.translation[a] - ta).abs() < RECOVERY_TOL,
                    "{what}: translation {:?}",
                    fit.translation
                );
            }
            assert!((det3(&fit.rotation) - 1.0).abs() < 1e-12);
            // The independent reference (Horn) agrees.
            let h = reference::similarity_fit(&src, &dst);
            assert!(max_abs_diff(&fit.rotation, &h.rotation) < RECOVERY_TOL);
            assert!((fit.scale - h.scale).abs() < RECOVERY_TOL);
        }
    }
}

#[test]
fn umeyama_never_returns_a_reflection() {
    let mirror = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    let rot = rodrigues([0.3, -1.0, 0.5], 1.2);
    let reflect = mat_mul(&rot, &mirror);
    let (scale, t) = (1.3, [0.1, -0.2, 0.3]);

    // Generic 3D points: no rotation maps them exactly; the best proper
    // rotation (the same as Horn's) has det +1 and leaves a residual.
    let src = cloud(30, 7);
    let dst: Vec<_> = src
        .iter()
        .map(|&p| transform(&reflect, scale, t, p))
        .collect();
    let fit = fit_similarity(&src, &dst);
    assert!((det3(&fit.rotation) - 1.0).abs() < 1e-12, "{fit:?}");
    let h = reference::similarity_fit(&src, &dst);
    assert!(max_abs_diff(&fit.rotation, &h.rotation) < RECOVERY_TOL);
    assert!((fit.scale - h.scale).abs() < RECOVERY_TOL);
    assert!(
        fit.scale < scale - 0.1,
        "a reflection cannot be fitted at full scale"
    );
    let residual: f64 = src
        .iter()
        .zip(&dst)
        .map(|(&p, q)| {
            let a = fit.apply(p);
            (0..3).map(|k| (a[k] - q[k]).powi(2)).sum::<f64>()
        })
        .sum();
    assert!(residual > 1e-4, "residual {residual}");

    // Planar points: mirroring through their plane equals a 180° turn within
    // it, so the fit is exact with a proper rotation.
    let flat: Vec<[f64; 3]> = cloud(21, 9).iter().map(|p| [p[0], p[1], 0.0]).collect();
    let dst: Vec<_> = flat
        .iter()
        .map(|&p| transform(&reflect, scale, t, p))
        .collect();
    let fit = fit_similarity(&flat, &dst);
    assert!((det3(&fit.rotation) - 1.0).abs() < 1e-12);
    assert!((fit.scale - scale).abs() < RECOVERY_TOL);
    for (&p, q) in flat.iter().zip(&dst) {
        let a = fit.apply(p);
        for k in 0..3 {
            assert!((a[k] - q[k]).abs() < RECOVERY_TOL, "{a:?} vs {q:?}");
        }
    }
}

#[test]
fn umeyama_handles_collinear_and_coincident_points() {
    // Collinear: the rotation is not unique, but the fit is exact.
    let line: Vec<[f64; 3]> = (0..10)
        .map(|i| [0.01 * i as f64, 0.02 * i as f64, 0.3])
        .collect();
    let rot = rodrigues([1.0, 1.0, 0.0], 0.7);
    let dst: Vec<_> = line
        .iter()
        .map(|&p| transform(&rot, 2.0, [0.0, 0.1, 0.0], p))
        .collect();
    let fit = fit_similarity(&line, &dst);
    assert!((det3(&fit.rotation) - 1.0).abs() < 1e-12);
    for (&p, q) in line.iter().zip(&dst) {
        let a = fit.apply(p);
        for k in 0..3 {
            assert!((a[k] - q[k]).abs() < RECOVERY_TOL);
        }
    }
    // All source points equal: everything maps to the target centroid.
    let same = vec![[0.1, 0.2, 0.3]; 5];
    let fit = fit_similarity(&same, &dst[..5]);
    assert_eq!(fit.scale, 0.0);
    let c = fit.apply([5.0, 5.0, 5.0]);
    for k in 0..3 {
        let mean: f64 = dst[..5].iter().map(|q| q[k]).sum::<f64>() / 5.0;
        assert!((c[k] - mean).abs() < 1e-12);
    }
}

// ---- MPJPE / PA-MPJPE ---------------------------------------------------------

fn keypoints(clips: usize, frames: usize, joints: usize, seed: u64) -> Vec<f32> {
    let r = rand_vec(clips * frames * joints * 3, seed);
    r.iter()
        .enumerate()
        .map(|(i, v)| 0.08 * v + if i % 3 == 2 { 0.5 } else { 0.0 })
        .collect()
}

fn assert_close_f64(what: &str, got: &[f64], want: &[f64], atol: f64, rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= atol + rtol * w.abs(),
            "{what}[{i}]: got {g} want {w} (atol {atol}, rtol {rtol})"
        );
    }
}

#[test]
fn pose_errors_match_reference_on_device_and_host() {
    let ctx = ctx();
    for &(clips, frames, joints) in &[
        (1, 1, 1),
        (1, 1, 21),
        (3, 7, 21),
        (2, 5, 5),
        (17, 30, 21),
        (65, 2, 21),
    ] {
        let shape = [clips, frames, joints, 3];
        let gt = keypoints(clips, frames, joints, clips as u64 * 7 + frames as u64);
        let noise = rand_vec(gt.len(), 99 + joints as u64);
        let pred: Vec<f32> = gt.iter().zip(&noise).map(|(g, n)| g + 0.02 * n).collect();
        let points = frames * joints;
        let want_m = reference::mpjpe_cm(&pred, &gt, clips, points);
        let want_pa = reference::pa_mpjpe_cm(&pred, &gt, clips, points);
        let want_frames = reference::frame_mpjpe_cm(&pred, &gt, clips, frames, joints);
        let what = format!("{shape:?}");

        let dev = pose_errors(
            &Tensor::from_slice(&ctx, &pred, &shape).unwrap(),
            &Tensor::from_slice(&ctx, &gt, &shape).unwrap(),
        )
        .unwrap();
        assert_close_f64(
            &format!("device mpjpe {what}"),
            &dev.mpjpe_cm,
            &want_m,
            POSE_ATOL_CM,
            POSE_RTOL,
        );
        assert_close_f64(
            &format!("device pa {what}"),
            &dev.pa_mpjpe_cm,
            &want_pa,
            POSE_ATOL_CM,
            POSE_RTOL,
        );
        let mut metrics = PoseMetrics::new();
        metrics.add_errors(&dev);
        assert_close_f64(
            &format!("device frames {what}"),
            &metrics.frame_mpjpe_cm(),
            &want_frames,
            POSE_ATOL_CM,
            POSE_RTOL,
        );

        let host = pose_errors_host(&pred, &gt, &shape).unwrap();
        assert_close_f64("host mpjpe", &host.mpjpe_cm, &want_m, HOST_ATOL_CM, 0.0);
        assert_close_f64("host pa", &host.pa_mpjpe_cm, &want_pa, HOST_ATOL_CM, 0.0);
        // Alignment can only reduce the error.
        for (pa, m) in host.pa_mpjpe_cm.iter().zip(&host.mpjpe_cm) {
            assert!(pa <= &(m + 1e-9), "PA {pa} > MPJPE {m}");
        }
    }
}

#[test]
fn pa_mpjpe_of_a_transformed_copy_is_zero_but_mpjpe_is_not() {
    let ctx = ctx();
    let (clips, frames, joints) = (4, 30, 21);
    let shape = [clips, frames, joints, 3];
    let gt = keypoints(clips, frames, joints, 5);
    // One similarity per clip over the whole trajectory.
    let mut pred = Vec::with_capacity(gt.len());
    for c in 0..clips {
        let rot = rodrigues([1.0, c as f64, 0.5], 0.4 + c as f64);
        let (s, t) = (0.7 + 0.3 * c as f64, [0.05, -0.1 * c as f64, 0.2]);
        for p in gt[c * frames * joints * 3..(c + 1) * frames * joints * 3].chunks(3) {
            let q = transform(&rot, s, t, [p[0] as f64, p[1] as f64, p[2] as f64]);
            pred.extend(q.map(|v| v as f32));
        }
    }
    let dev = pose_errors(
        &Tensor::from_slice(&ctx, &pred, &shape).unwrap(),
        &Tensor::from_slice(&ctx, &gt, &shape).unwrap(),
    )
    .unwrap();
    let host = pose_errors_host(&pred, &gt, &shape).unwrap();
    for e in [&dev, &host] {
        for c in 0..clips {
            assert!(e.pa_mpjpe_cm[c] < 1e-3, "clip {c}: PA {}", e.pa_mpjpe_cm[c]);
            assert!(e.mpjpe_cm[c] > 1.0, "clip {c}: MPJPE {}", e.mpjpe_cm[c]);
        }
    }
    // Frame-wise transforms are NOT removed: one fit per whole trajectory.
    let mut wobble = gt.clone();
    for (i, v) in wobble.iter_mut().enumerate() {
        let frame = (i / (joints * 3)) % frames;
        if i % 3 == 0 {
            *v += 0.01 * (frame as f32 - 15.0);
        }
    }
    let e = pose_errors_host(&wobble, &gt, &shape).unwrap();
    assert!(
        e.pa_mpjpe_cm.iter().all(|&v| v > 0.1),
        "{:?}",
        e.pa_mpjpe_cm
    );
}

#[test]
fn pose_metrics_average_over_clips_across_batches() {
    let ctx = ctx();
    let shape = [5, 3, 21, 3];
    let gt = keypoints(5, 3, 21, 11);
    let pred = keypoints(5, 3, 21, 12);
    let whole = pose_errors_host(&pred, &gt, &shape).unwrap();
    let mut m = PoseMetrics::new();
    let per = 3 * 21 * 3;
    m.add(
        &Tensor::from_slice(&ctx, &pred[..2 * per], &[2, 3, 21, 3]).unwrap(),
        &Tensor::from_slice(&ctx, &gt[..2 * per], &[2, 3, 21, 3]).unwrap(),
    )
    .unwrap();
    m.add_host(&pred[2 * per..], &gt[2 * per..], &[3, 3, 21, 3])
        .unwrap();
    assert_eq!(m.clips(), 5);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!((m.mpjpe_cm() - mean(&whole.mpjpe_cm)).abs() < POSE_ATOL_CM);
    assert!((m.pa_mpjpe_cm() - mean(&whole.pa_mpjpe_cm)).abs() < POSE_ATOL_CM);
    assert!(PoseMetrics::new().mpjpe_cm().is_nan());
}

#[test]
fn pose_errors_reject_bad_shapes() {
    let ctx = ctx();
    let a = Tensor::zeros(&ctx, &[2, 3, 21, 3]);
    let b = Tensor::zeros(&ctx, &[2, 4, 21, 3]);
    let e = pose_errors(&a, &b).unwrap_err().to_string();
    assert!(
        e.contains("[2, 3, 21, 3]") && e.contains("[2, 4, 21, 3]"),
        "{e}"
    );
    let c = Tensor::zeros(&ctx, &[2, 3, 21]);
    let e = pose_errors(&c, &c).unwrap_err().to_string();
    assert!(e.contains("[2, 3, 21]"), "{e}");
    let e = pose_errors_host(&[0.0; 5], &[0.0; 6], &[1, 1, 2, 3])
        .unwrap_err()
        .to_string();
    assert!(e.contains("5 predicted"), "{e}");
}

// ---- contacts -----------------------------------------------------------------

fn device_counts(pred: &[f32], labels: &[u8], scores: ContactScores) -> [ContactCounts; 2] {
    let ctx = ctx();
    let n = pred.len();
    let p = Tensor::from_slice(&ctx, pred, &[n]).unwrap();
    let packed = upload_contacts(&ctx, labels).unwrap();
    let dense: Vec<f32> = labels.iter().map(|&l| (l != 0) as u8 as f32).collect();
    let dense = Tensor::from_slice(&ctx, &dense, &[n]).unwrap();
    [
        contact_counts(&p, scores, ContactLabels::PackedU8(&packed)).unwrap(),
        contact_counts(&p, scores, ContactLabels::Dense(&dense)).unwrap(),
    ]
}

#[test]
fn f1_on_hand_computed_cases() {
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // (logits, labels, precision, recall, f1)
    #[allow(clippy::type_complexity)]
    let cases: &[(&[f32], &[u8], f64, f64, f64)] = &[
        // All correct.
        (&[3.0, -1.0, 2.0, -4.0], &[1, 0, 1, 0], 1.0, 1.0, 1.0),
        // Nothing predicted: precision 0 by convention, F1 0.
        (&[-3.0, -1.0, -2.0, -4.0], &[1, 0, 1, 0], 0.0, 0.0, 0.0),
        // Half: 2 of 4 predicted are right, 2 of 4 contacts found.
        (
            &[1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0],
            &[1, 1, 0, 0, 1, 1, 0, 0],
            0.5,
            0.5,
            0.5,
        ),
        // Empty ground truth: recall 0 by convention; precision 0 (all wrong).
        (&[1.0, -1.0, 1.0], &[0, 0, 0], 0.0, 0.0, 0.0),
        // Empty ground truth, nothing predicted: every ratio is 0/0 -> 0.
        (&[-1.0, -1.0], &[0, 0], 0.0, 0.0, 0.0),
        // Precision 1, recall 1/3: F1 = 2·(1/3)/(4/3) = 1/2.
        (&[1.0, -1.0, -1.0, -5.0], &[1, 1, 1, 0], 1.0, 1.0 / 3.0, 0.5),
        // sigmoid(0) = 0.5 is not > 0.5: a zero logit is no contact.
        (&[0.0, 1e-6], &[1, 1], 1.0, 0.5, 2.0 / 3.0),
    ];
    for (i, &(pred, labels, p, r, f1)) in cases.iter().enumerate() {
        let host = contact_counts_host(pred, ContactScores::Logits, labels);
        for (which, c) in
            [("host", host)]
                .into_iter()
                .chain(["packed", "dense"].into_iter().zip(device_counts(
                    pred,
                    labels,
                    ContactScores::Logits,
                )))
        {
            assert_eq!(c, host, "case {i} {which}");
            assert!(
                close(c.precision(), p) && close(c.recall(), r) && close(c.f1(), f1),
                "case {i} {which}: P {} R {} F1 {}, want {p} {r} {f1}",
                c.precision(),
                c.recall(),
                c.f1()
            );
        }
        let (rp, rr, rf) = {
            let (tp, fp, fn_) = reference::contact_counts(pred, 0.0, labels);
            reference::precision_recall_f1(tp, fp, fn_)
        };
        assert!(
            close(rp, p) && close(rr, r) && close(rf, f1),
            "case {i} reference"
        );
    }
    // Probabilities threshold at 0.5.
    let c = contact_counts_host(&[0.5, 0.51, 0.2], ContactScores::Probabilities, &[1, 1, 0]);
    assert_eq!((c.true_positives, c.false_negatives, c.entries), (1, 1, 3));
    assert_eq!(c.true_negatives(), 1);
}

#[test]
fn contact_counts_match_reference_at_awkward_sizes() {
    for &n in &[1usize, 3, 7, 17, 33, 130, 1031, 5 * 7 * 778, 70_001] {
        for scores in [ContactScores::Logits, ContactScores::Probabilities] {
            let r = rand_vec(n, n as u64);
            let pred: Vec<f32> = match scores {
                ContactScores::Logits => r.iter().map(|v| 4.0 * v).collect(),
                ContactScores::Probabilities => r.iter().map(|v| 0.5 + 0.5 * v).collect(),
            };
            // ~30% contacts, labels with other non-zero bytes than 1 too.
            let labels: Vec<u8> = rand_vec(n, n as u64 + 5)
                .iter()
                .map(|&v| if v > 0.4 { 1 + (v * 10.0) as u8 } else { 0 })
                .collect();
            let (tp, fp, fn_) = reference::contact_counts(&pred, scores.threshold(), &labels);
            for c in device_counts(&pred, &labels, scores) {
                assert_eq!(
                    (
                        c.true_positives,
                        c.false_positives,
                        c.false_negatives,
                        c.entries
                    ),
                    (tp, fp, fn_, n as u64),
                    "n={n} {scores:?}"
                );
            }
        }
    }
}

#[test]
fn contact_metrics_micro_average_over_batches() {
    let ctx = ctx();
    // Batch 1: 1 of 1 right; batch 2: 1 of 4 predictions right, 1 of 2 found.
    let mut m = ContactMetrics::new(ContactScores::Logits);
    let p1 = Tensor::from_slice(&ctx, &[1.0, -1.0], &[1, 2]).unwrap();
    let l1 = upload_contacts(&ctx, &[1, 0]).unwrap();
    m.add(&p1, ContactLabels::PackedU8(&l1)).unwrap();
    m.add_host(&[1.0, 1.0, 1.0, 1.0, -1.0], &[1, 0, 0, 0, 1]);
    assert_eq!(
        m.counts,
        ContactCounts {
            true_positives: 2,
            false_positives: 3,
            false_negatives: 1,
            entries: 7
        }
    );
    // Micro: P = 2/5, R = 2/3 (the macro mean of batch P would be 0.625).
    assert!((m.precision() - 0.4).abs() < 1e-12);
    assert!((m.recall() - 2.0 / 3.0).abs() < 1e-12);
    assert!((m.f1() - 0.5).abs() < 1e-12);
    let mut pose = PoseMetrics::new();
    pose.add_host(&[0.0; 3], &[0.03, 0.04, 0.0], &[1, 1, 1, 3])
        .unwrap();
    let s = MetricsSummary::new(&pose, &m);
    assert!((s.mpjpe_cm - 5.0).abs() < 1e-5 && s.pa_mpjpe_cm < 1e-9);
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"contact_f1\":0.5"), "{json}");
}

#[test]
fn contact_counts_reject_bad_labels() {
    let ctx = ctx();
    let pred = Tensor::zeros(&ctx, &[2, 3, 778]);
    let short = Tensor::from_u32(&ctx, &pack_contacts(&[0; 100]), &[25]).unwrap();
    let e = contact_counts(
        &pred,
        ContactScores::Logits,
        ContactLabels::PackedU8(&short),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("[25]") && e.contains("[2, 3, 778]") && e.contains("1167"),
        "{e}"
    );
    let dense = Tensor::zeros(&ctx, &[6, 778]);
    let e = contact_counts(&pred, ContactScores::Logits, ContactLabels::Dense(&dense))
        .unwrap_err()
        .to_string();
    assert!(e.contains("[6, 778]") && e.contains("[2, 3, 778]"), "{e}");
    let as_u32 = Tensor::from_u32(&ctx, &vec![0; 4668], &[2, 3, 778]).unwrap();
    let e = contact_counts(&pred, ContactScores::Logits, ContactLabels::Dense(&as_u32))
        .unwrap_err()
        .to_string();
    assert!(e.contains("F32") && e.contains("U32"), "{e}");
}

/// Timing at a paper-sized evaluation batch (512 clips × 30 frames × 778
/// vertices; 21 keypoints): `cargo test --release --test metrics -- --ignored
/// --nocapture`.
#[test]
#[ignore]
fn time_metrics_at_512_clips() {
    use std::time::Instant;
    let ctx = ctx();
    let mut cases = latentact::metrics::bench_cases(&ctx).unwrap();
    for case in &mut cases {
        let r = latentact::bench::time_case(&ctx, case, 3.0, "test").unwrap();
        println!(
            "device {} {:?}: {:.3} ms ({})",
            r.name, r.shape, r.ms, r.adapter
        );
    }
    let n = 512 * 30 * 778;
    let pred: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.2)
        .collect();
    let labels: Vec<u8> = (0..n).map(|i| ((i * 104729) % 5 == 0) as u8).collect();
    let t = Instant::now();
    let reps = 10;
    let mut c = ContactCounts::default();
    for _ in 0..reps {
        c = contact_counts_host(std::hint::black_box(&pred), ContactScores::Logits, &labels);
    }
    println!(
        "host contact_counts [512, 30, 778]: {:.3} ms (tp {})",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64,
        c.true_positives
    );
    let p = Tensor::from_slice(&ctx, &pred, &[512, 30, 778]).unwrap();
    ctx.sync().unwrap();
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(p.to_vec().unwrap());
    }
    println!(
        "readback of the [512, 30, 778] logits the host path needs: {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    let kp = 512 * 30 * 21 * 3;
    let a: Vec<f32> = (0..kp).map(|i| ((i * 31) % 97) as f32 * 1e-3).collect();
    let b: Vec<f32> = (0..kp).map(|i| ((i * 17) % 89) as f32 * 1e-3).collect();
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(pose_errors_host(&a, &b, &[512, 30, 21, 3]).unwrap());
    }
    println!(
        "host pose_errors [512, 30, 21, 3]: {:.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
}
