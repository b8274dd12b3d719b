//! nn layers: PyTorch parameter names and shapes, and forwards composed from
//! the reference ops (Linear = x Wᵀ + b, Conv3d, MultiheadAttention with the
//! stacked in_proj split into q/k/v and heads split/merged).

mod common;

use common::{assert_close, ctx};
use latentact::autograd::Tape;
use latentact::nn::{
    Conv3d, HostRng, Linear, MultiheadAttention, ParamStore, TransformerDecoderLayer,
};
use latentact::Tensor;
use latentact_reference::{attention as ref_attention, conv3d as ref_conv, matmul as ref_mm};

fn host(p: &ParamStore, name: &str) -> Vec<f32> {
    p.get(name).unwrap().to_vec().unwrap()
}

#[test]
fn parameter_names_and_shapes_follow_pytorch() {
    let ctx = ctx();
    let mut p = ParamStore::new();
    let mut rng = HostRng::new(1);
    TransformerDecoderLayer::new(&ctx, &mut p, &mut rng, "decoder.layers.0", 16, 2, 64, 0.2)
        .unwrap();
    let shapes: Vec<(String, Vec<usize>)> = p
        .tensors
        .iter()
        .map(|(n, t)| (n.clone(), t.shape().to_vec()))
        .collect();
    let want: &[(&str, &[usize])] = &[
        ("decoder.layers.0.linear1.bias", &[64]),
        ("decoder.layers.0.linear1.weight", &[64, 16]),
        ("decoder.layers.0.linear2.bias", &[16]),
        ("decoder.layers.0.linear2.weight", &[16, 64]),
        ("decoder.layers.0.multihead_attn.in_proj_bias", &[48]),
        ("decoder.layers.0.multihead_attn.in_proj_weight", &[48, 16]),
        ("decoder.layers.0.multihead_attn.out_proj.bias", &[16]),
        ("decoder.layers.0.multihead_attn.out_proj.weight", &[16, 16]),
        ("decoder.layers.0.norm1.bias", &[16]),
        ("decoder.layers.0.norm1.weight", &[16]),
        ("decoder.layers.0.norm2.bias", &[16]),
        ("decoder.layers.0.norm2.weight", &[16]),
        ("decoder.layers.0.norm3.bias", &[16]),
        ("decoder.layers.0.norm3.weight", &[16]),
        ("decoder.layers.0.self_attn.in_proj_bias", &[48]),
        ("decoder.layers.0.self_attn.in_proj_weight", &[48, 16]),
        ("decoder.layers.0.self_attn.out_proj.bias", &[16]),
        ("decoder.layers.0.self_attn.out_proj.weight", &[16, 16]),
    ];
    let want: Vec<(String, Vec<usize>)> = want
        .iter()
        .map(|(n, s)| (n.to_string(), s.to_vec()))
        .collect();
    assert_eq!(shapes, want);
    // PyTorch's default Linear init bound is 1/sqrt(fan_in).
    assert!(host(&p, "decoder.layers.0.linear2.weight")
        .iter()
        .all(|v| v.abs() <= 0.125));
}

#[test]
fn linear_and_conv3d_match_the_reference() {
    let ctx = ctx();
    let mut p = ParamStore::new();
    let mut rng = HostRng::new(2);
    let lin = Linear::new(&ctx, &mut p, &mut rng, "lin", 7, 5, true).unwrap();
    let conv = Conv3d::new(&ctx, &mut p, &mut rng, "conv", 2, 3, 3, 1).unwrap();
    let tape = Tape::new();
    let bound = p.bind(&tape);
    let x0 = common::rand_vec(2 * 3 * 7, 3);
    let y = lin
        .forward(
            &bound,
            &tape.constant(Tensor::from_slice(&ctx, &x0, &[2, 3, 7]).unwrap()),
        )
        .unwrap();
    let (want, _) = ref_mm::matmul(
        &x0,
        &[6, 7],
        &host(&p, "lin.weight"),
        &[5, 7],
        false,
        true,
        Some(&host(&p, "lin.bias")),
        "none",
    );
    assert_close("linear", &y.value.to_vec().unwrap(), &want, 1e-5, 1e-5);

    let v0 = common::rand_vec(2 * 2 * 4 * 5 * 6, 4);
    let y = conv
        .forward(
            &bound,
            &tape.constant(Tensor::from_slice(&ctx, &v0, &[2, 2, 4, 5, 6]).unwrap()),
            true,
        )
        .unwrap();
    let (want, shape) = ref_conv::conv3d(
        &v0,
        [2, 2, 4, 5, 6],
        &host(&p, "conv.weight"),
        [3, 2, 3, 3, 3],
        Some(&host(&p, "conv.bias")),
        1,
        true,
    );
    assert_eq!(y.shape(), &shape);
    assert_close("conv3d", &y.value.to_vec().unwrap(), &want, 5e-5, 1e-5);
}

#[test]
fn multihead_attention_matches_the_reference_composition() {
    let ctx = ctx();
    let (b, tq, tk, d, heads) = (2, 5, 7, 12, 3);
    let dh = d / heads;
    let mut p = ParamStore::new();
    let mut rng = HostRng::new(5);
    let mha = MultiheadAttention::new(&ctx, &mut p, &mut rng, "attn", d, heads).unwrap();
    let (q0, kv0) = (
        common::rand_vec(b * tq * d, 6),
        common::rand_vec(b * tk * d, 7),
    );
    let tape = Tape::new();
    let bound = p.bind(&tape);
    let q = tape.constant(Tensor::from_slice(&ctx, &q0, &[b, tq, d]).unwrap());
    let kv = tape.constant(Tensor::from_slice(&ctx, &kv0, &[b, tk, d]).unwrap());
    let y = mha
        .forward(&bound, &q, &kv, &kv, None)
        .unwrap()
        .value
        .to_vec()
        .unwrap();

    // Reference: project with row blocks of in_proj, split heads, attend, merge, out_proj.
    let (w, bias) = (
        host(&p, "attn.in_proj_weight"),
        host(&p, "attn.in_proj_bias"),
    );
    let proj = |x: &[f32], rows: usize, part: usize| {
        ref_mm::matmul(
            x,
            &[rows, d],
            &w[part * d * d..(part + 1) * d * d],
            &[d, d],
            false,
            true,
            Some(&bias[part * d..(part + 1) * d]),
            "none",
        )
        .0
    };
    let (qp, kp, vp) = (
        proj(&q0, b * tq, 0),
        proj(&kv0, b * tk, 1),
        proj(&kv0, b * tk, 2),
    );
    let split = |x: &[f32], t: usize| -> Vec<f32> {
        let mut out = vec![0f32; x.len()];
        for bi in 0..b {
            for ti in 0..t {
                for h in 0..heads {
                    for c in 0..dh {
                        out[((bi * heads + h) * t + ti) * dh + c] =
                            x[(bi * t + ti) * d + h * dh + c];
                    }
                }
            }
        }
        out
    };
    let shapes = ref_attention::Shapes {
        bh: b * heads,
        tq,
        tk,
        d: dh,
        dv: dh,
    };
    let (att, _) = ref_attention::attention(
        &split(&qp, tq),
        &split(&kp, tk),
        &split(&vp, tk),
        None,
        &shapes,
        1.0 / (dh as f64).sqrt(),
    );
    let mut merged = vec![0f32; b * tq * d];
    for bi in 0..b {
        for h in 0..heads {
            for ti in 0..tq {
                for c in 0..dh {
                    merged[(bi * tq + ti) * d + h * dh + c] =
                        att[((bi * heads + h) * tq + ti) * dh + c];
                }
            }
        }
    }
    let (want, _) = ref_mm::matmul(
        &merged,
        &[b * tq, d],
        &host(&p, "attn.out_proj.weight"),
        &[d, d],
        false,
        true,
        Some(&host(&p, "attn.out_proj.bias")),
        "none",
    );
    assert_close("multihead attention", &y, &want, 1e-5, 1e-4);
}
