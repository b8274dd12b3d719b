//! Where the stages after InterCode take the interpolation setting's goal
//! image (`GoalInput`): ours, a slot of its own (the learned unknown when
//! forecasting), or the official sum of the first and goal features in the
//! one image input, the goal slot then all zeros.

mod common;
mod model_toy;

use latentact::autograd::Tape;
use latentact::model::contact_module::{ContactModule, ContactUnknown, ContactVolume, GridRange};
use latentact::model::inputs::{frame_has_contact, Choices, ClipInputs, GoalInput};
use latentact::nn::{HostRng, ParamStore};

#[test]
fn the_goal_goes_to_its_slot_or_into_the_image_sum() {
    let ctx = common::ctx();
    let data = model_toy::dataset("goal_input", 4, 8);
    let batch = model_toy::batch(&data, 4);
    let range = GridRange::from_points(&batch.contact_points, &frame_has_contact(&batch)).unwrap();
    let mut store = ParamStore::new();
    let rng = &mut HostRng::new(5);
    let contact = ContactModule::new(
        &ctx,
        &mut store,
        rng,
        "contact_module",
        range,
        (ContactUnknown::Features, ContactVolume::Centroid),
    )
    .unwrap();
    let w = batch.dims.image;
    store
        .add_learned(&ctx, rng, "goal_unknown", &[w], 0.1)
        .unwrap();
    let unknown = store.get("goal_unknown").unwrap().to_vec().unwrap();
    // Samples 0 and 2 interpolate; 1 and 3 forecast; hand features for all.
    let choices = Choices {
        hand: vec![true; 4],
        interp: vec![true, false, true, false],
    };
    let tape = Tape::new();
    let p = store.bind(&tape);
    let build = |g| {
        let i = ClipInputs::build(
            &store,
            &p,
            &tape,
            &batch,
            &choices,
            &contact,
            "goal_unknown",
            g,
        )
        .unwrap();
        (
            i.image.value.to_vec().unwrap(),
            i.goal.value.to_vec().unwrap(),
        )
    };
    let row = |v: &[f32], b: usize| v[b * w..(b + 1) * w].to_vec();
    let (image, goal) = build(GoalInput::Slot);
    let (sum, zeros) = build(GoalInput::Sum);
    for b in 0..4 {
        let first = row(&batch.image_features, b);
        let target = row(&batch.goal_features, b);
        assert_eq!(
            row(&image, b),
            first,
            "slot: sample {b}'s image is the first frame's"
        );
        if choices.interp[b] {
            assert_eq!(row(&goal, b), target, "slot: sample {b}'s goal");
            let want: Vec<f32> = first.iter().zip(&target).map(|(a, g)| a + g).collect();
            assert_eq!(row(&sum, b), want, "sum: sample {b} holds first + goal");
        } else {
            assert_eq!(
                row(&goal, b),
                unknown,
                "slot: forecast takes the learned unknown"
            );
            assert_eq!(
                row(&sum, b),
                first,
                "sum: forecast holds the first frame alone"
            );
        }
    }
    assert!(
        zeros.iter().all(|&v| v == 0.0),
        "sum: the goal slot is all zeros"
    );
}
