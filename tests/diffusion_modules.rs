//! The diffusion modules: the sinusoidal table's closed form, the
//! TimestepEmbedder against a host computation (and its gradient reaching
//! both layers), the condition-dropout mask's frequency and effect.

mod common;

use common::{assert_close, ctx};
use latentact::autograd::{reduce::sum_all, Tape};
use latentact::diffusion::{
    drop_condition, keep_mask, sinusoidal_table, CondDropout, TimestepEmbedder,
};
use latentact::nn::{DeviceRng, HostRng, Mode, ParamStore};
use latentact::Tensor;

#[test]
fn the_sinusoidal_table_has_its_closed_form() {
    let (steps, dim) = (1000, 8);
    let pe = sinusoidal_table(steps, dim);
    for t in [0usize, 1, 17, 999] {
        for i in 0..dim / 2 {
            let w = 10000f64.powf(-((2 * i) as f64) / dim as f64);
            let a = t as f64 * w;
            assert!((pe[t * dim + 2 * i] as f64 - a.sin()).abs() < 1e-7);
            assert!((pe[t * dim + 2 * i + 1] as f64 - a.cos()).abs() < 1e-7);
        }
    }
    // Frequency 1 in the first pair: sin t, cos t.
    assert!((pe[17 * dim] as f64 - 17f64.sin()).abs() < 1e-7);
}

fn silu(x: f64) -> f64 {
    x / (1.0 + (-x).exp())
}

#[test]
fn timestep_embedder_is_linear_silu_linear_of_the_encoding() {
    let ctx = ctx();
    let (steps, dim) = (1000, 6);
    let mut store = ParamStore::new();
    let emb = TimestepEmbedder::new(
        &ctx,
        &mut store,
        &mut HostRng::new(3),
        "embed_timestep",
        dim,
        steps,
    )
    .unwrap();
    let names: Vec<&str> = store.tensors.keys().map(|s| s.as_str()).collect();
    assert_eq!(
        names,
        [
            "embed_timestep.time_embed.0.bias",
            "embed_timestep.time_embed.0.weight",
            "embed_timestep.time_embed.2.bias",
            "embed_timestep.time_embed.2.weight",
        ]
    );
    let t = [0u32, 999, 5];
    let tape = Tape::new();
    let p = store.bind(&tape);
    let out = emb
        .forward(&p, &Tensor::from_u32(&ctx, &t, &[3]).unwrap())
        .unwrap();
    assert_eq!(out.shape(), [3, dim]);
    let read = |n: &str| {
        store
            .read(&format!("embed_timestep.time_embed.{n}"))
            .unwrap()
    };
    let (w1, b1, w2, b2) = (
        read("0.weight"),
        read("0.bias"),
        read("2.weight"),
        read("2.bias"),
    );
    let pe = sinusoidal_table(steps, dim);
    let mut want = Vec::new();
    for &ti in &t {
        let x = &pe[ti as usize * dim..(ti as usize + 1) * dim];
        let h: Vec<f64> = (0..dim)
            .map(|o| {
                silu(
                    b1[o] as f64
                        + (0..dim)
                            .map(|i| w1[o * dim + i] as f64 * x[i] as f64)
                            .sum::<f64>(),
                )
            })
            .collect();
        want.extend((0..dim).map(|o| {
            (b2[o] as f64 + (0..dim).map(|i| w2[o * dim + i] as f64 * h[i]).sum::<f64>()) as f32
        }));
    }
    assert_close("embedding", &out.value.to_vec().unwrap(), &want, 1e-6, 1e-5);
    // Both layers receive a gradient.
    let grads = tape.backward(&sum_all(&out).unwrap()).unwrap();
    let updated = p.grads_for_update(&grads);
    assert_eq!(updated.len(), 4);
    for g in updated {
        assert!(
            g.grad.to_vec().unwrap().iter().any(|&v| v != 0.0),
            "{}",
            g.name
        );
    }
}

#[test]
fn condition_dropout_zeroes_whole_samples_at_its_rate() {
    let ctx = ctx();
    let mut rng = DeviceRng::new(11);
    let n = 20_000;
    let keep = keep_mask(&ctx, n, 0.1, &mut rng).unwrap().to_vec().unwrap();
    assert!(keep.iter().all(|&k| k == 0.0 || k == 1.0));
    let dropped = keep.iter().filter(|&&k| k == 0.0).count() as f64 / n as f64;
    // Standard error sqrt(0.09 / 20000) = 0.0021: a 5-sigma band.
    assert!((dropped - 0.1).abs() < 0.0106, "dropped fraction {dropped}");
    assert!(keep_mask(&ctx, 100, 0.0, &mut rng)
        .unwrap()
        .to_vec()
        .unwrap()
        .iter()
        .all(|&k| k == 1.0));
    assert!(keep_mask(&ctx, 100, 1.0, &mut rng)
        .unwrap()
        .to_vec()
        .unwrap()
        .iter()
        .all(|&k| k == 0.0));

    // A [4, 2, 3] condition: dropped samples become zero, kept ones stay.
    let tape = Tape::new();
    let c: Vec<f32> = (0..24).map(|i| i as f32 + 1.0).collect();
    let cond = tape.leaf(Tensor::from_slice(&ctx, &c, &[4, 2, 3]).unwrap());
    let keep = Tensor::from_slice(&ctx, &[1.0, 0.0, 0.0, 1.0], &[4]).unwrap();
    let out = drop_condition(&cond, &keep)
        .unwrap()
        .value
        .to_vec()
        .unwrap();
    for b in 0..4 {
        let kept = b == 0 || b == 3;
        for j in 0..6 {
            assert_eq!(out[b * 6 + j], if kept { c[b * 6 + j] } else { 0.0 });
        }
    }
    // Outside training the dropout is the identity; in training with p = 0.5
    // some of 64 samples are dropped, whole.
    let cond = tape.leaf(Tensor::full(&ctx, 2.0, &[64, 5]));
    let same = CondDropout { p: 0.5 }
        .apply(&cond, &mut Mode::eval())
        .unwrap();
    assert_eq!(same.value.to_vec().unwrap(), vec![2.0; 320]);
    let out = CondDropout { p: 0.5 }
        .apply(&cond, &mut Mode::train(4))
        .unwrap()
        .value
        .to_vec()
        .unwrap();
    let rows: Vec<f32> = out
        .chunks(5)
        .map(|r| {
            assert!(r.iter().all(|&v| v == r[0]));
            r[0]
        })
        .collect();
    let zeros = rows.iter().filter(|&&v| v == 0.0).count();
    assert!(
        (16..=48).contains(&zeros),
        "{zeros} of 64 dropped at p = 0.5"
    );
}
