//! Diagnostic (ignored): trains InterCode at the small preset on the dataset
//! at $RVQ_DATA and prints, per quantizer, the residual's scale, the spread of
//! its squared distances to the codes and the codes' use.
mod common;
use latentact::data::SplitKind;
use latentact::model::contact_module::GridRange;
use latentact::model::inputs::frame_has_contact;
use latentact::model::intercode::InterCode;
use latentact::model::{Preset, Stage};
use latentact::nn::Mode;
use latentact::ops::vq::vq_distances;
use latentact::optim::{AdamW, AdamWConfig};

fn stats(x: &[f32], d: usize, cb: &[f32], k: usize) -> String {
    let n = x.len() / d;
    let mean: Vec<f32> = (0..d)
        .map(|j| (0..n).map(|r| x[r * d + j]).sum::<f32>() / n as f32)
        .collect();
    let norm2 = (0..n)
        .map(|r| (0..d).map(|j| x[r * d + j].powi(2)).sum::<f32>())
        .sum::<f32>()
        / n as f32;
    let var = (0..n)
        .map(|r| {
            (0..d)
                .map(|j| (x[r * d + j] - mean[j]).powi(2))
                .sum::<f32>()
        })
        .sum::<f32>()
        / n as f32;
    // nearest and second nearest squared distances
    let (mut g1, mut g2, mut used) = (0.0f64, 0.0f64, vec![0u32; k]);
    for r in 0..n {
        let mut ds: Vec<(f32, usize)> = (0..k)
            .map(|c| {
                (
                    (0..d)
                        .map(|j| (x[r * d + j] - cb[c * d + j]).powi(2))
                        .sum::<f32>(),
                    c,
                )
            })
            .collect();
        ds.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
        g1 += ds[0].0 as f64;
        g2 += (ds[1].0 - ds[0].0) as f64;
        used[ds[0].1] += 1;
    }
    let u = used.iter().filter(|&&c| c > 0).count();
    format!("|x|^2 {norm2:.3} var {var:.3} nearest d2 {:.4} gap2nd {:.4} (/tau 0.5: {:.3}) argmin-used {u}/{k}", g1 / n as f64, g2 / n as f64, 2.0 * g2 / n as f64)
}

#[test]
#[ignore]
fn rvq_diagnostics() {
    let dir = std::env::var("RVQ_DATA").expect("RVQ_DATA");
    let steps: usize = std::env::var("RVQ_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let data = latentact::data::Dataset::open(std::path::Path::new(&dir)).unwrap();
    let split = data.split(SplitKind::Task).unwrap().clone();
    let all = data.batch(&split.train);
    let range = GridRange::from_points(&all.contact_points, &frame_has_contact(&all)).unwrap();
    let preset = Preset::small();
    let mut m = InterCode::new(&common::ctx(), &preset, all.dims, range, 0).unwrap();
    if let Some(t) = std::env::var("RVQ_TAU").ok().and_then(|s| s.parse().ok()) {
        m.rvq.tau = t;
    }
    let mut opt = AdamW::new(AdamWConfig {
        lr: 3e-4,
        ..AdamWConfig::default()
    });
    let mut mode = Mode::train(1);
    let mut step = 0;
    'outer: for epoch in 0.. {
        for b in data.batches(&split.train, 32, Some(epoch), true) {
            let r = m.train_step(&b, &mut opt, 3e-4, &mut mode).unwrap();
            step += 1;
            if step % 10 == 0 || step == 1 {
                let cb: Vec<String> = r
                    .codebook
                    .iter()
                    .map(|s| format!("{:.0}%/{:.1}", s.usage * 100.0, s.perplexity))
                    .collect();
                eprintln!(
                    "step {step} total {:.4} {:?} | {}",
                    r.total,
                    r.terms
                        .iter()
                        .map(|(n, v)| format!("{n} {v:.4}"))
                        .collect::<Vec<_>>(),
                    cb.join(" ")
                );
            }
            if step >= steps {
                break 'outer;
            }
        }
    }
    let b = data.batch(&split.train[..32]);
    let x = m.encoder_features(&b).unwrap();
    let d = preset.d_model;
    let mut res = x.to_vec().unwrap();
    let codes = m.encoder_codes(&b).unwrap();
    for (q, codes_q) in codes.iter().enumerate().take(preset.quantizers) {
        let cb = m.rvq.codebook(&m.store, q).unwrap().to_vec().unwrap();
        eprintln!("q{q}: {}", stats(&res, d, &cb, preset.codebook_size));
        let idx = codes_q.to_vec_u32().unwrap();
        for (r, &i) in idx.iter().enumerate() {
            for j in 0..d {
                res[r * d + j] -= cb[i as usize * d + j];
            }
        }
    }
    let _ = vq_distances;
    let eval = m.eval_loss(&b).unwrap();
    eprintln!("eval on 32 train clips: {:?}", eval);
}
