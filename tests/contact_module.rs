//! The contact module's two stand-ins for a missing contact point
//! (`ContactUnknown`): ours, a learned output vector, and the official
//! learned 16³ input volume (`models/vq/encdec.py` ContactModule).

mod common;

use latentact::autograd::{reduce::sum_all, Tape};
use latentact::model::contact_module::{
    heatmaps, ContactModule, ContactUnknown, GridRange, FEATURES, GRID,
};
use latentact::nn::{HostRng, ParamStore};

const RANGE: GridRange = GridRange {
    min: [-0.2, -0.1, 0.3],
    max: [0.2, 0.25, 0.7],
};

/// Three frames: a known point, no point, a second known point.
const POINTS: [f32; 9] = [0.05, 0.02, 0.41, 0.0, 0.0, 0.0, -0.1, 0.2, 0.66];
const KNOWN: [bool; 3] = [true, false, true];

fn module(unknown: ContactUnknown) -> (ParamStore, ContactModule) {
    let ctx = common::ctx();
    let mut store = ParamStore::new();
    let m = ContactModule::new(
        &ctx,
        &mut store,
        &mut HostRng::new(3),
        "contact_module",
        RANGE,
        unknown,
    )
    .unwrap();
    (store, m)
}

fn rows(v: &[f32]) -> Vec<&[f32]> {
    v.chunks(FEATURES).collect()
}

#[test]
fn each_unknown_registers_its_own_parameter() {
    let (ours, _) = module(ContactUnknown::Features);
    assert_eq!(ours.tensors["contact_module.unknown"].shape(), &[FEATURES]);
    assert!(!ours.tensors.contains_key("contact_module.unknown_contact"));
    let (official, _) = module(ContactUnknown::Volume);
    assert_eq!(
        official.tensors["contact_module.unknown_contact"].shape(),
        &[GRID, GRID, GRID]
    );
    assert!(!official.tensors.contains_key("contact_module.unknown"));
    // The checkpoint's names say which one a model was built with.
    assert_eq!(
        ContactUnknown::of_checkpoint(ours.tensors.keys()),
        ContactUnknown::Features
    );
    assert_eq!(
        ContactUnknown::of_checkpoint(official.tensors.keys()),
        ContactUnknown::Volume
    );
    for u in ContactUnknown::ALL {
        assert_eq!(ContactUnknown::parse(u.name()), Ok(u));
    }
    let err = ContactUnknown::parse("vector").unwrap_err();
    assert!(
        err.contains("\"vector\"") && err.contains("features or volume"),
        "{err}"
    );
}

#[test]
fn ours_puts_the_learned_vector_in_place_of_the_output() {
    let (store, m) = module(ContactUnknown::Features);
    let tape = Tape::new();
    let p = store.bind(&tape);
    let out = m.forward(&store, &p, &tape, &POINTS, &KNOWN).unwrap();
    assert_eq!(out.shape(), &[3, FEATURES]);
    let out = out.value.to_vec().unwrap();
    let unknown = store.read("contact_module.unknown").unwrap();
    assert_eq!(rows(&out)[1], unknown.as_slice());
    assert_ne!(rows(&out)[0], unknown.as_slice());
}

/// The official stand-in goes through the convs: with the unknown volume
/// set to the heatmap of a point, the frame without a point reads exactly
/// as a frame with that point does; and the volume gets a gradient from
/// the unknown frames only.
#[test]
fn official_puts_the_learned_volume_in_place_of_the_heatmap() {
    let (store, m) = module(ContactUnknown::Volume);
    let point = &POINTS[6..9];
    let volume = heatmaps(&RANGE, point, &[true]);
    store.tensors["contact_module.unknown_contact"]
        .write(&volume)
        .unwrap();
    let tape = Tape::new();
    let p = store.bind(&tape);
    let out = m.forward(&store, &p, &tape, &POINTS, &KNOWN).unwrap();
    let values = out.value.to_vec().unwrap();
    let r = rows(&values);
    // The same input through the same kernels: equal to rounding. At the
    // initialisation the heatmap moves the features by only ~1e-5 (four
    // ReLU-pool stages of a 0.06-peak volume), so the tolerance is tight.
    common::assert_close("unknown frame vs known frame", r[1], r[2], 1e-7, 0.0);
    let apart = r[0]
        .iter()
        .zip(r[2])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        apart > 5e-6,
        "two different points gave features {apart} apart"
    );
    let grads = tape.backward(&sum_all(&out).unwrap()).unwrap();
    let g = grads
        .get(p.get("contact_module.unknown_contact").unwrap())
        .expect("the unknown volume gets a gradient")
        .to_vec()
        .unwrap();
    assert!(g.iter().any(|v| *v != 0.0));

    // All frames known: the volume takes no part.
    let tape = Tape::new();
    let p = store.bind(&tape);
    let out = m
        .forward(&store, &p, &tape, &POINTS, &[true, true, true])
        .unwrap();
    let grads = tape.backward(&sum_all(&out).unwrap()).unwrap();
    let g = grads
        .get(p.get("contact_module.unknown_contact").unwrap())
        .map(|t| t.to_vec().unwrap())
        .unwrap_or_default();
    assert!(
        g.iter().all(|v| *v == 0.0),
        "known frames moved the unknown volume"
    );
}

/// A wrong point count is an error naming the module.
#[test]
fn official_checks_its_inputs() {
    let (store, m) = module(ContactUnknown::Volume);
    let tape = Tape::new();
    let p = store.bind(&tape);
    let err = m
        .forward(&store, &p, &tape, &POINTS[..6], &KNOWN)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("contact_module") && err.contains("6 point"),
        "{err}"
    );
}

/// A user's clip (`predict --contact-point`) has no contact labels; its
/// point must still reach the module as known, on the first frame.
#[test]
fn a_users_contact_point_is_known() {
    use latentact::data::FeatureDims;
    use latentact::model::inputs::first_contact_points;
    use latentact::pipeline::predict::single_clip_batch;
    let dims = FeatureDims {
        pose: 70,
        vertices: 778,
        image: 4,
        text: 3,
    };
    let batch = single_clip_batch(dims, 5, &[0.1; 4], None, &[0.2; 3], [0.03, -0.02, 0.5]).unwrap();
    assert!(batch.contacts.iter().all(|&c| c == 0.0));
    let (points, known) = first_contact_points(&batch);
    assert_eq!(known, vec![true]);
    assert_eq!(points, vec![0.03, -0.02, 0.5]);
}
