//! The text prior (`model::text_prior`) is added, frozen, to the trajectory a
//! model predicts: a stored prior moves HCTFormer's prediction by exactly
//! the prior of the clip's text, and a training step leaves it unchanged.

mod common;
mod model_toy;

use latentact::model::contact_module::GridRange;
use latentact::model::hctformer::HctFormer;
use latentact::model::text_prior::{TextPrior, BIAS, WEIGHT};
use latentact::model::{Conditioning, Predict, Preset, Setting, SteppedModel, Variant};
use latentact::nn::{HostRng, Mode};
use latentact::optim::{AdamW, AdamWConfig};

fn cond() -> Conditioning {
    Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    }
}

#[test]
fn a_stored_prior_is_added_to_the_prediction_and_stays_frozen() {
    let ctx = common::ctx();
    let preset = Preset::tiny();
    let data = model_toy::dataset("prior", 8, preset.frames);
    let batch = model_toy::batch(&data, 8);
    let range = GridRange {
        min: [0.0, 0.0, 0.35],
        max: [0.35, 0.06, 0.45],
    };
    // The identity normaliser: the model's units are the raw ones.
    let mut model = HctFormer::new(&ctx, &preset, batch.dims, range, 3).unwrap();
    let without = model.predict(&batch, cond()).unwrap().trajectory;

    let out_dim = preset.frames * batch.dims.pose;
    let mut rng = HostRng::new(9);
    let mut prior = TextPrior::zero(batch.dims.text, out_dim);
    prior.weight = rng.normal_vec(batch.dims.text * out_dim, 0.01);
    prior.bias = rng.normal_vec(out_dim, 0.1);
    prior.store_into(&mut model.store).unwrap();
    let with = model.predict(&batch, cond()).unwrap().trajectory;
    let want = prior.predict(&batch.text_features);
    let worst = with
        .iter()
        .zip(&without)
        .zip(&want)
        .map(|((w, o), p)| (w - o - p).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "prediction moved by the prior ± {worst}");

    let before = (
        model.store.get(WEIGHT).unwrap().to_vec().unwrap(),
        model.store.get(BIAS).unwrap().to_vec().unwrap(),
    );
    let mut opt = AdamW::new(AdamWConfig::default());
    model
        .step(&batch, Some((&mut opt, 1e-3, &mut Mode::train(1))))
        .unwrap();
    assert_eq!(model.store.get(WEIGHT).unwrap().to_vec().unwrap(), before.0);
    assert_eq!(model.store.get(BIAS).unwrap().to_vec().unwrap(), before.1);

    // A prior of another shape is refused, naming the tensor.
    let err = TextPrior::zero(batch.dims.text, out_dim + 1)
        .store_into(&mut model.store)
        .unwrap_err()
        .to_string();
    assert!(err.contains(WEIGHT), "{err}");
}
