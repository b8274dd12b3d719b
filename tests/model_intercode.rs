//! InterCode and its residual VQ at the tiny preset (D 32, K 32, Q 2, T 8)
//! on the structured toy world.

mod common;
mod model_toy;

use latentact::autograd::Tape;
use latentact::model::contact_module::GridRange;
use latentact::model::inputs::frame_has_contact;
use latentact::model::intercode::InterCode;
use latentact::model::rvq::ResidualVq;
use latentact::model::{Preset, Stage};
use latentact::nn::{HostRng, Mode, ParamStore};
use latentact::optim::{AdamW, AdamWConfig};
use latentact::Tensor;

fn model(data: &latentact::data::Dataset, batch: &latentact::data::ClipBatch) -> InterCode {
    let _ = data;
    let range = GridRange::from_points(&batch.contact_points, &frame_has_contact(batch)).unwrap();
    InterCode::new(&common::ctx(), &Preset::tiny(), batch.dims, range, 3).unwrap()
}

#[test]
fn intercode_loss_falls_and_codebook_is_used() {
    let data = model_toy::dataset("intercode_train", 16, 8);
    let batch = model_toy::batch(&data, 16);
    let mut m = model(&data, &batch);
    let mut opt = AdamW::new(AdamWConfig {
        lr: 1e-3,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(5);
    let first = m.eval_loss(&batch).err();
    // Evaluation before any training batch: the codebook is not initialised.
    assert!(
        first.is_some_and(|e| e.to_string().contains("never initialised")),
        "eval before training must name the uninitialised codebook"
    );
    let mut totals = Vec::new();
    let mut last = None;
    for _ in 0..40 {
        let r = m.train_step(&batch, &mut opt, 1e-3, &mut mode).unwrap();
        assert!(r.total.is_finite(), "{r:?}");
        let names: Vec<&str> = r.terms.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "pose",
                "pose_split",
                "contact",
                "translation",
                "rotation",
                "keypoints",
                "commit"
            ]
        );
        assert_eq!(r.codebook.len(), 2);
        totals.push(r.total);
        last = Some(r);
    }
    let eval = m.eval_loss(&batch).unwrap();
    eprintln!("intercode totals {totals:?}\neval {eval:?}\nlast {last:?}");
    // Measured (lavapipe): 0.275 -> 0.101 over 40 steps; eval codebook use
    // 0.44 / 0.38 (perplexity 9.6 / 8.0).
    assert!(
        totals[39] < 0.5 * totals[0],
        "train loss {} -> {}",
        totals[0],
        totals[39]
    );
    // Codebook use after training (eval, argmin over the 128 frames).
    for (q, s) in eval.codebook.iter().enumerate() {
        assert!(
            s.usage >= 0.1,
            "quantizer {q} uses {} of its codes",
            s.usage
        );
        assert!(
            s.perplexity > 2.0,
            "quantizer {q} perplexity {}",
            s.perplexity
        );
    }
    // Codes for the Indexer: one [B·T] tensor per quantizer, argmin, deterministic.
    let a = m.encoder_codes(&batch).unwrap();
    let b = m.encoder_codes(&batch).unwrap();
    assert_eq!(a.len(), 2);
    assert_eq!(a[0].shape(), [16 * 8]);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.to_vec_u32().unwrap(), y.to_vec_u32().unwrap());
    }
    let (traj, logits) = m.reconstruct(&batch).unwrap();
    assert_eq!(traj.len(), 16 * 8 * 70);
    assert_eq!(logits.len(), 16 * 8 * 778);
    assert!(traj.iter().chain(&logits).all(|v| v.is_finite()));
}

#[test]
fn rvq_initialises_from_first_batch_and_eval_is_argmin() {
    let ctx = common::ctx();
    let (n, k, d) = (40, 8, 4);
    let mut store = ParamStore::new();
    let mut rvq = ResidualVq::new(&ctx, &mut store, "q", 2, k, d).unwrap();
    // Decay 1 keeps the initial codebook (sum = x row, count = 1) through
    // the update; no dropout: both layers run.
    rvq.decay = 1.0;
    rvq.dropout_p = 0.0;
    let xs = common::rand_vec(n * d, 9);
    let x = Tensor::from_slice(&ctx, &xs, &[n, d]).unwrap();
    let tape = Tape::new();
    let mut mode = Mode::train(1);
    let out = rvq
        .forward_train(
            &mut store,
            &tape.leaf(x.clone()),
            &mut mode,
            &mut HostRng::new(2),
        )
        .unwrap();
    assert_eq!(out.indices.len(), 2);
    let cb0 = store.get("q.layers.0.codebook").unwrap().to_vec().unwrap();
    assert_eq!(cb0, xs[..k * d].to_vec(), "layer 0 = the first K rows of x");
    assert_eq!(
        store
            .get("q.layers.1.initialised")
            .unwrap()
            .to_vec()
            .unwrap(),
        [1.0]
    );
    // Layer 1 was initialised from the residual x - x_q(layer 0).
    let idx0 = out.indices[0].to_vec_u32().unwrap();
    let cb1 = store.get("q.layers.1.codebook").unwrap().to_vec().unwrap();
    for r in 0..k {
        let c = idx0[r] as usize;
        for j in 0..d {
            let want = xs[r * d + j] - cb0[c * d + j];
            assert!((cb1[r * d + j] - want).abs() < 1e-6);
        }
    }
    // Eval: argmin of the squared distance on the host, twice the same.
    let t2 = Tape::new();
    let e1 = rvq.forward_eval(&store, &t2.constant(x.clone())).unwrap();
    let e2 = rvq.forward_eval(&store, &t2.constant(x.clone())).unwrap();
    let i1 = e1.indices[0].to_vec_u32().unwrap();
    assert_eq!(i1, e2.indices[0].to_vec_u32().unwrap());
    for r in 0..n {
        let dist = |c: usize| -> f32 {
            (0..d)
                .map(|j| (xs[r * d + j] - cb0[c * d + j]).powi(2))
                .sum()
        };
        let best = (0..k).min_by(|&a, &b| dist(a).total_cmp(&dist(b))).unwrap();
        assert!(dist(i1[r] as usize) <= dist(best) + 1e-6, "row {r}");
    }
    // The output is the sum of both layers' codes.
    let q = e1.quantized.value.to_vec().unwrap();
    let i2 = e1.indices[1].to_vec_u32().unwrap();
    for r in 0..n {
        for j in 0..d {
            let want = cb0[i1[r] as usize * d + j] + cb1[i2[r] as usize * d + j];
            assert!((q[r * d + j] - want).abs() < 1e-5);
        }
    }
}

#[test]
fn rvq_quantize_dropout_skips_upper_layers() {
    let ctx = common::ctx();
    let (n, k, d) = (16, 4, 4);
    let mut store = ParamStore::new();
    let mut rvq = ResidualVq::new(&ctx, &mut store, "q", 3, k, d).unwrap();
    rvq.dropout_p = 1.0;
    let x = Tensor::from_slice(&ctx, &common::rand_vec(n * d, 4), &[n, d]).unwrap();
    let mut mode = Mode::train(1);
    let mut host = HostRng::new(7);
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..30 {
        let tape = Tape::new();
        let out = rvq
            .forward_train(&mut store, &tape.leaf(x.clone()), &mut mode, &mut host)
            .unwrap();
        seen.insert(out.indices.len());
        assert_eq!(out.indices.len(), out.batch_counts.len());
    }
    // Always dropping: some cutoff below 3 each time, and 1..=3 all occur.
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), [1, 2, 3]);
    // A dead code is reset from the batch: with 16 rows and 4 codes, every
    // code ends up with a finite value that is a batch row or an average.
    let cb = store.get("q.layers.0.codebook").unwrap().to_vec().unwrap();
    assert!(cb.iter().all(|v| v.is_finite()));
}

/// Training with tau 0 picks the nearest code (the official gumbel_sample
/// without noise); with the official tau 0.5 the Gumbel noise decides the
/// code once the squared distances differ by much less than tau, as they do
/// for the residuals of layers 1.. (see docs/rvq.md).
#[test]
fn rvq_train_tau_zero_is_argmin_and_gumbel_dominates_small_residuals() {
    let ctx = common::ctx();
    let (n, k, d) = (64, 16, 8);
    let xs = common::rand_vec(n * d, 21);
    let ys = common::rand_vec(n * d, 22);
    // Fraction of rows whose training code differs from the argmin code on
    // the second batch y scaled by `scale`.
    let mismatch = |tau: f32, scale: f32| -> f32 {
        let mut store = ParamStore::new();
        let mut rvq = ResidualVq::new(&ctx, &mut store, "q", 1, k, d).unwrap();
        rvq.decay = 1.0;
        rvq.dropout_p = 0.0;
        rvq.tau = tau;
        let mut mode = Mode::train(3);
        let mut host = HostRng::new(4);
        let sc = |v: &[f32]| -> Tensor {
            let v: Vec<f32> = v.iter().map(|a| a * scale).collect();
            Tensor::from_slice(&ctx, &v, &[n, d]).unwrap()
        };
        let tape = Tape::new();
        rvq.forward_train(&mut store, &tape.leaf(sc(&xs)), &mut mode, &mut host)
            .unwrap();
        let y = sc(&ys);
        let want = rvq.encode(&store, &y).unwrap()[0].to_vec_u32().unwrap();
        let got = rvq
            .forward_train(&mut store, &tape.leaf(y), &mut mode, &mut host)
            .unwrap()
            .indices[0]
            .to_vec_u32()
            .unwrap();
        let diff = want.iter().zip(&got).filter(|(a, b)| a != b).count();
        diff as f32 / n as f32
    };
    assert_eq!(mismatch(0.0, 1.0), 0.0, "tau 0 must be argmin");
    assert_eq!(mismatch(0.0, 0.05), 0.0, "tau 0 must be argmin");
    // Rows of scale 0.05: squared gaps ~0.01, far below tau 0.5.
    let small = mismatch(0.5, 0.05);
    assert!(
        small > 0.7,
        "at residual scale the Gumbel draw should rarely be the argmin ({small})"
    );
}

/// Adds a hidden per-clip offset h (uniform in [-1, 1), seeded by the clip)
/// to the first `HIDDEN_DIMS` trajectory dims of every frame: nothing in the
/// conditioning shows h, so only the codes can carry it.
const HIDDEN_DIMS: usize = 10;

fn with_hidden_offset(batch: &mut latentact::data::ClipBatch, seed: u64) {
    let pose = batch.dims.pose;
    let h = common::rand_vec(batch.len(), seed);
    for (c, &hc) in h.iter().enumerate() {
        for t in 0..batch.frames {
            let row = (c * batch.frames + t) * pose;
            for v in &mut batch.trajectory[row..row + HIDDEN_DIMS] {
                *v += hc;
            }
        }
    }
}

/// RMS error of the reconstruction on the hidden dims of `batch`.
fn hidden_rmse(m: &mut InterCode, batch: &latentact::data::ClipBatch) -> f32 {
    let (traj, _) = m.reconstruct(batch).unwrap();
    let pose = batch.dims.pose;
    let (mut se, mut n) = (0.0f64, 0usize);
    for row in 0..batch.len() * batch.frames {
        for j in 0..HIDDEN_DIMS {
            let i = row * pose + j;
            se += ((traj[i] - batch.trajectory[i]) as f64).powi(2);
            n += 1;
        }
    }
    (se / n as f64).sqrt() as f32
}

/// The reconstruction reads what only the codes carry: with a hidden
/// per-clip offset (std 0.58) on held-out clips, the code readout brings the
/// error on those dims well below the offset's own spread, and below the
/// decoder without it, which reaches the codes only through its memory.
#[test]
fn intercode_code_readout_reconstructs_what_only_the_codes_carry() {
    let data = model_toy::dataset("intercode_hidden", 48, 8);
    let train_clips: Vec<u32> = (0..32).collect();
    let test_clips: Vec<u32> = (32..48).collect();
    let mut train = data.batch(&train_clips);
    with_hidden_offset(&mut train, 31);
    let mut test = data.batch(&test_clips);
    with_hidden_offset(&mut test, 32);
    let run = |readout: bool| -> f32 {
        let mut preset = Preset::tiny();
        preset.code_readout = readout;
        let range =
            GridRange::from_points(&train.contact_points, &frame_has_contact(&train)).unwrap();
        let mut m = InterCode::new(&common::ctx(), &preset, train.dims, range, 3).unwrap();
        m.weights.keypoints = 0.0;
        let mut opt = AdamW::new(AdamWConfig {
            lr: 2e-3,
            ..AdamWConfig::default()
        });
        let mut mode = Mode::train(5);
        for _ in 0..STEPS {
            m.train_step(&train, &mut opt, 2e-3, &mut mode).unwrap();
        }
        hidden_rmse(&mut m, &test)
    };
    const STEPS: usize = 150;
    let (with, without) = (run(true), run(false));
    eprintln!("held-out hidden-dim RMSE: readout {with}, none {without} (offset std 0.58)");
    assert!(with < 0.25, "with the readout: {with}");
    assert!(
        with < 0.7 * without,
        "readout {with} against none {without}"
    );
}

/// The official decoder input (`InterCodeImages::PerFrame`): InterCode's
/// reconstruction reads each frame's own image features, so changing frame
/// 3's features moves the reconstruction there, and the first-frame input
/// (ours) ignores them. Without per-frame features the model says what to do.
#[test]
fn intercode_per_frame_images_reach_the_decoder() {
    use latentact::model::inputs::InterCodeImages;
    let data = model_toy::dataset("intercode_frames", 8, 8);
    let mut batch = model_toy::batch(&data, 8);
    let (t, w) = (batch.frames, batch.dims.image);
    batch.frame_features = common::rand_vec(batch.len() * t * w, 21);
    let mut m = model(&data, &batch);
    m.preset.intercode_images = InterCodeImages::PerFrame;
    let mut opt = AdamW::new(AdamWConfig {
        lr: 1e-3,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(5);
    for _ in 0..3 {
        m.train_step(&batch, &mut opt, 1e-3, &mut mode).unwrap();
    }
    let mut changed = batch.clone();
    for b in 0..batch.len() {
        for v in &mut changed.frame_features[(b * t + 3) * w..(b * t + 4) * w] {
            *v = -3.0 * *v + 1.0;
        }
    }
    let frame_diff = |x: &[f32], y: &[f32], f: usize| -> f32 {
        let p = batch.dims.pose;
        (0..batch.len())
            .map(|b| {
                let r = (b * t + f) * p..(b * t + f + 1) * p;
                x[r.clone()]
                    .iter()
                    .zip(&y[r])
                    .map(|(a, c)| (a - c).abs())
                    .fold(0.0, f32::max)
            })
            .fold(0.0, f32::max)
    };
    let (base, _) = m.reconstruct(&batch).unwrap();
    let (moved, _) = m.reconstruct(&changed).unwrap();
    assert!(
        frame_diff(&base, &moved, 3) > 1e-4,
        "per-frame: frame 3's features must reach frame 3"
    );
    m.preset.intercode_images = InterCodeImages::First;
    let (a, _) = m.reconstruct(&batch).unwrap();
    let (b, _) = m.reconstruct(&changed).unwrap();
    assert_eq!(a, b, "first-frame input must ignore frame_features");

    m.preset.intercode_images = InterCodeImages::PerFrame;
    let mut none = batch.clone();
    none.frame_features.clear();
    let e = m.reconstruct(&none).unwrap_err().to_string();
    assert!(e.contains("--frame-features"), "{e}");
}
