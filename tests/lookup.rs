//! The lookup floors of `eval`: nearest-neighbour retrieval returns a train
//! clip itself for a train clip, and a clip of the same action for a
//! held-out one; the per-action mean averages exactly the action's clips.

mod model_toy;

use latentact::model::lookup::{fit, LookupKey};
use latentact::model::{Conditioning, Setting, Variant};

fn cond(setting: Setting, variant: Variant) -> Conditioning {
    Conditioning {
        setting,
        variant,
        stochastic: false,
    }
}

#[test]
fn nearest_neighbour_retrieves_itself_and_the_same_action() {
    let data = model_toy::dataset("lookup_nn", 32, 6);
    let train: Vec<u32> = (0..24).collect();
    let mut nn = fit(&data, &train, LookupKey::Nearest).unwrap();
    let per_clip = 6 * data.manifest.dims.pose;
    let train_batch = data.batch(&train);
    for c in [
        cond(Setting::Forecast, Variant::Hand),
        cond(Setting::Interp, Variant::NoHand),
    ] {
        let p = nn.predict(&train_batch, c).unwrap();
        assert_eq!(p.trajectory, train_batch.trajectory, "{c:?}");
        // Retrieved contacts are the train clip's labels as confident logits.
        for (l, &y) in p.contact_logits.iter().zip(&train_batch.contacts) {
            assert_eq!(*l > 0.0, y > 0.5, "{c:?}");
        }
    }
    let held_out = data.batch(&(24..32).collect::<Vec<_>>());
    let p = nn
        .predict(&held_out, cond(Setting::Forecast, Variant::Hand))
        .unwrap();
    for i in 0..held_out.len() {
        let got = &p.trajectory[i * per_clip..(i + 1) * per_clip];
        let source = (0..train_batch.len())
            .find(|&j| &train_batch.trajectory[j * per_clip..(j + 1) * per_clip] == got)
            .expect("a retrieved trajectory is a train clip's");
        assert_eq!(
            train_batch.labels[source].action, held_out.labels[i].action,
            "held-out clip {i}: retrieved a clip of another action"
        );
    }
}

#[test]
fn action_mean_averages_the_clips_of_the_action() {
    let data = model_toy::dataset("lookup_mean", 16, 4);
    let train: Vec<u32> = (0..16).collect();
    let batch = data.batch(&train);
    let mut lookup = fit(&data, &train, LookupKey::Action).unwrap();
    let p = lookup
        .predict(&batch, cond(Setting::Forecast, Variant::Hand))
        .unwrap();
    let per_clip = 4 * data.manifest.dims.pose;
    let action = batch.labels[0].action;
    let members: Vec<usize> = (0..batch.len())
        .filter(|&j| batch.labels[j].action == action)
        .collect();
    assert!(members.len() >= 2, "the toy world repeats actions");
    for k in 0..per_clip {
        let mean = members
            .iter()
            .map(|&j| batch.trajectory[j * per_clip + k] as f64)
            .sum::<f64>()
            / members.len() as f64;
        assert!((p.trajectory[k] as f64 - mean).abs() < 1e-5, "dim {k}");
    }
}
