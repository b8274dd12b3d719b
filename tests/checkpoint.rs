//! Checkpoints: round trips in each storage dtype, optimiser state, and a
//! clear error for every kind of bad file.

mod common;

use std::collections::BTreeMap;

use common::{ctx, rand_vec};
use latentact::checkpoint::{load, save, CheckpointInfo, RngState, Storage};
use latentact::optim::adamw::ParamGrad;
use latentact::optim::{AdamW, AdamWConfig};
use latentact::Tensor;

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-ckpt-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn model(seed: u64) -> BTreeMap<String, Tensor> {
    let ctx = ctx();
    let mut p = BTreeMap::new();
    p.insert(
        "encoder.layers.0.self_attn.in_proj_weight".into(),
        Tensor::from_slice(&ctx, &rand_vec(96, seed), &[12, 8]).unwrap(),
    );
    p.insert(
        "encoder.layers.0.self_attn.in_proj_bias".into(),
        Tensor::from_slice(&ctx, &rand_vec(12, seed + 1), &[12]).unwrap(),
    );
    p
}

fn info() -> CheckpointInfo {
    let mut extra = BTreeMap::new();
    extra.insert("preset".to_string(), "tiny".to_string());
    CheckpointInfo {
        step: 42,
        rng: RngState {
            seed: 7,
            offset: 123_456,
        },
        extra,
    }
}

#[test]
fn round_trip_each_storage_dtype() {
    for (storage, tol) in [
        (Storage::F32, 0.0),
        (Storage::F16, 1e-3),
        (Storage::BF16, 8e-3),
    ] {
        let src = model(1);
        let path = scratch(&format!("rt-{storage:?}.safetensors"));
        save(&path, &src, None, &info(), storage).unwrap();
        let dst = model(99);
        let got = load(&path, &dst, None).unwrap();
        assert_eq!(got, info());
        for (name, t) in &src {
            let a = t.to_vec().unwrap();
            let b = dst[name].to_vec().unwrap();
            common::assert_close(&format!("{storage:?} {name}"), &b, &a, tol, tol);
        }
    }
}

#[test]
fn optimiser_state_round_trips() {
    let ctx = ctx();
    let src = model(3);
    let mut opt = AdamW::new(AdamWConfig::default());
    let grads: Vec<Tensor> = src
        .values()
        .map(|t| Tensor::full(&ctx, 0.5, t.shape()))
        .collect();
    let pg: Vec<ParamGrad> = src
        .iter()
        .zip(&grads)
        .map(|((n, v), g)| ParamGrad {
            name: n,
            value: v,
            grad: g,
        })
        .collect();
    opt.update(&pg, 1e-3).unwrap();
    opt.update(&pg, 1e-3).unwrap();
    let path = scratch("opt.safetensors");
    save(&path, &src, Some(&opt), &info(), Storage::F32).unwrap();
    let dst = model(4);
    let mut opt2 = AdamW::new(AdamWConfig::default());
    load(&path, &dst, Some(&mut opt2)).unwrap();
    assert_eq!(opt2.step, 2);
    for name in src.keys() {
        assert_eq!(
            opt2.state[name].v.to_vec().unwrap(),
            opt.state[name].v.to_vec().unwrap()
        );
    }
}

#[test]
fn truncated_checkpoint_is_a_clear_error() {
    let path = scratch("trunc.safetensors");
    save(&path, &model(5), None, &info(), Storage::F32).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
    let err = format!("{:#}", load(&path, &model(6), None).unwrap_err());
    assert!(
        err.contains("trunc.safetensors") && err.contains("truncated"),
        "{err}"
    );
}

#[test]
fn mislabelled_checkpoint_names_missing_and_unexpected() {
    let ctx = ctx();
    let mut src = model(7);
    let w = src
        .remove("encoder.layers.0.self_attn.in_proj_weight")
        .unwrap();
    src.insert("encoder.layers.0.self_attn.in_proj_weights".into(), w);
    src.insert("decoder.extra".into(), Tensor::zeros(&ctx, &[2]));
    let path = scratch("mislabel.safetensors");
    save(&path, &src, None, &info(), Storage::F32).unwrap();
    let err = format!("{:#}", load(&path, &model(8), None).unwrap_err());
    assert!(
        err.contains("missing parameter \"encoder.layers.0.self_attn.in_proj_weight\""),
        "{err}"
    );
    assert!(
        err.contains("unexpected tensor \"encoder.layers.0.self_attn.in_proj_weights\""),
        "{err}"
    );
    assert!(err.contains("unexpected tensor \"decoder.extra\""), "{err}");
}

#[test]
fn wrong_shape_checkpoint_names_both_shapes() {
    let ctx = ctx();
    let mut src = model(9);
    src.insert(
        "encoder.layers.0.self_attn.in_proj_bias".into(),
        Tensor::zeros(&ctx, &[13]),
    );
    let path = scratch("shape.safetensors");
    save(&path, &src, None, &info(), Storage::F16).unwrap();
    let dst = model(10);
    let before = dst["encoder.layers.0.self_attn.in_proj_weight"]
        .to_vec()
        .unwrap();
    let err = format!("{:#}", load(&path, &dst, None).unwrap_err());
    assert!(
        err.contains("in_proj_bias") && err.contains("[13]") && err.contains("[12]"),
        "{err}"
    );
    // Nothing is loaded half-way.
    assert_eq!(
        dst["encoder.layers.0.self_attn.in_proj_weight"]
            .to_vec()
            .unwrap(),
        before
    );
}

#[test]
fn non_finite_values_and_foreign_files_are_rejected() {
    let ctx = ctx();
    let mut src = model(11);
    src.insert(
        "encoder.layers.0.self_attn.in_proj_bias".into(),
        Tensor::full(&ctx, f32::NAN, &[12]),
    );
    let path = scratch("nan.safetensors");
    save(&path, &src, None, &info(), Storage::F32).unwrap();
    let err = format!("{:#}", load(&path, &model(12), None).unwrap_err());
    assert!(
        err.contains("in_proj_bias") && err.contains("non-finite"),
        "{err}"
    );

    let mut plain = BTreeMap::new();
    plain.insert(
        "x".to_string(),
        latentact::tensor_io::HostTensor::F32 {
            shape: vec![1],
            data: vec![1.0],
        },
    );
    let path = scratch("foreign.safetensors");
    latentact::tensor_io::write_safetensors(&path, &plain).unwrap();
    let err = format!("{:#}", load(&path, &model(13), None).unwrap_err());
    assert!(err.contains("not a latentact checkpoint"), "{err}");
}
