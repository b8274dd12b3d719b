//! Bench cases of the training path: backward passes and whole steps, each
//! beside its forward-only twin so the ratio shows what the backward costs.

use std::sync::Arc;

use crate::autograd::{attention::attention_var, conv3d, loss, matmul::matmul_var, Tape};
use crate::bench::BenchCase;
use crate::nn::{HostRng, Mode, ParamStore, TransformerEncoderLayer};
use crate::ops::matmul::Activation;
use crate::optim::{AdamW, AdamWConfig};
use crate::runtime::{Context, Result, Tensor};

fn filled(ctx: &Arc<Context>, shape: &[usize], seed: u64) -> Result<Tensor> {
    let n = shape.iter().product();
    Tensor::from_slice(ctx, &HostRng::new(seed).uniform_vec(n, -1.0, 1.0), shape)
}

/// A Linear layer's matmul ([B·T, K] x [N, K]ᵀ) forward, and forward+backward.
fn linear_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (rows, k, n) = (960, 512, 512);
    let flops = 2.0 * (rows * k * n) as f64;
    let mut cases = Vec::new();
    for backward in [false, true] {
        let x = filled(ctx, &[32, 30, k], 1)?;
        let w = filled(ctx, &[n, k], 2)?;
        let g = filled(ctx, &[32, 30, n], 3)?;
        cases.push(BenchCase {
            name: if backward {
                "train/linear_fwd_bwd".into()
            } else {
                "train/linear_fwd".into()
            },
            shape: vec![rows, k, n],
            flops: Some(if backward { 3.0 * flops } else { flops }),
            bytes: None,
            run: Box::new(move || {
                let tape = Tape::new();
                let (xv, wv) = (tape.leaf(x.clone()), tape.leaf(w.clone()));
                let y = matmul_var(&xv, &wv, None, false, true, Activation::None)?;
                if backward {
                    tape.backward_with(&y, g.clone())?;
                }
                Ok(())
            }),
        });
    }
    Ok(cases)
}

fn attention_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    for d in [64, 128, 512] {
        let (bh, t) = (32, 30);
        let flops = 4.0 * (bh * t * t * d) as f64;
        for backward in [false, true] {
            let (q, k, v) = (
                filled(ctx, &[bh, t, d], 1)?,
                filled(ctx, &[bh, t, d], 2)?,
                filled(ctx, &[bh, t, d], 3)?,
            );
            let g = filled(ctx, &[bh, t, d], 4)?;
            cases.push(BenchCase {
                name: if backward {
                    "train/attention_fwd_bwd".into()
                } else {
                    "train/attention_fwd".into()
                },
                shape: vec![bh, t, t, d],
                // The backward recomputes the scores and does four more products.
                flops: Some(if backward { 3.0 * flops } else { flops }),
                bytes: None,
                run: Box::new(move || {
                    let tape = Tape::new();
                    let (qv, kv, vv) = (
                        tape.leaf(q.clone()),
                        tape.leaf(k.clone()),
                        tape.leaf(v.clone()),
                    );
                    let y = attention_var(&qv, &kv, &vv, None, None)?;
                    if backward {
                        tape.backward_with(&y, g.clone())?;
                    }
                    Ok(())
                }),
            });
        }
    }
    Ok(cases)
}

/// One post-norm encoder layer (1 head, FFN 4D) at T = 30, batch 32: the
/// forward alone, and forward + backward + AdamW (a training step).
fn encoder_step_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    for d in [128, 512] {
        let (b, t) = (32, 30);
        // Matmul FLOPs of the forward: qkv + out projections and the FFN.
        let fwd_flops = 2.0 * (b * t) as f64 * (4.0 * (d * d) as f64 + 8.0 * (d * d) as f64)
            + 4.0 * (b * t * t * d) as f64;
        for train in [false, true] {
            let mut store = ParamStore::new();
            let mut rng = HostRng::new(1);
            let layer =
                TransformerEncoderLayer::new(ctx, &mut store, &mut rng, "layer", d, 1, 4 * d, 0.0)?;
            let x = filled(ctx, &[b, t, d], 5)?;
            let target = filled(ctx, &[b, t, d], 6)?;
            let mut opt = AdamW::new(AdamWConfig {
                lr: 1e-4,
                ..AdamWConfig::default()
            });
            let mut mode = if train { Mode::train(1) } else { Mode::eval() };
            cases.push(BenchCase {
                name: if train {
                    "train/encoder_layer_step".into()
                } else {
                    "train/encoder_layer_fwd".into()
                },
                shape: vec![b, t, d],
                flops: Some(if train { 3.0 * fwd_flops } else { fwd_flops }),
                bytes: None,
                run: Box::new(move || {
                    let tape = Tape::new();
                    let p = store.bind(&tape);
                    let xv = tape.constant(x.clone());
                    let y = layer.forward(&p, &xv, None, &mut mode)?;
                    if train {
                        let l = loss::mse(&y, &target)?;
                        let grads = tape.backward(&l)?;
                        opt.update(&p.grads_for_update(&grads), 1e-4)?;
                    }
                    Ok(())
                }),
            });
        }
    }
    Ok(cases)
}

/// The contact module's hot layer: Conv3d(1 -> 4, k3, p1) + ReLU over 480
/// volumes of 16³ (SPEC §4), forward and forward + backward (dw, db; the
/// heatmap input is a constant, so no dx, as in training).
fn conv3d_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let (n, cin, cout, s) = (480, 1, 4, 16);
    let flops = 2.0 * (n * cout * s * s * s * cin * 27) as f64;
    let mut cases = Vec::new();
    for backward in [false, true] {
        let x = filled(ctx, &[n, cin, s, s, s], 1)?;
        let w = filled(ctx, &[cout, cin, 3, 3, 3], 2)?;
        let b = filled(ctx, &[cout], 3)?;
        let g = filled(ctx, &[n, cout, s, s, s], 4)?;
        cases.push(BenchCase {
            name: if backward {
                "train/conv3d_fwd_bwd".into()
            } else {
                "train/conv3d_fwd".into()
            },
            shape: vec![n, cin, s, s, s, cout],
            flops: Some(if backward { 2.0 * flops } else { flops }),
            bytes: None,
            run: Box::new(move || {
                let tape = Tape::new();
                let (xv, wv, bv) = (
                    tape.constant(x.clone()),
                    tape.leaf(w.clone()),
                    tape.leaf(b.clone()),
                );
                let y = conv3d::conv3d(&xv, &wv, Some(&bv), 1, true)?;
                if backward {
                    tape.backward_with(&y, g.clone())?;
                }
                Ok(())
            }),
        });
    }
    Ok(cases)
}

pub fn cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = linear_cases(ctx)?;
    cases.extend(conv3d_cases(ctx)?);
    cases.extend(attention_cases(ctx)?);
    cases.extend(encoder_step_cases(ctx)?);
    Ok(cases)
}
