//! The contact module's two stand-ins for a missing contact point
//! (`ContactUnknown`): ours, a learned output vector, and the official
//! learned 16³ input volume (`models/vq/encdec.py` ContactModule).

mod common;

use latentact::autograd::{reduce::sum_all, Tape};
use latentact::choice::Choice;
use latentact::model::contact_module::{
    heatmaps, ContactModule, ContactRows, ContactUnknown, ContactVolume, GridRange, FEATURES, GRID,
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
        (unknown, ContactVolume::Centroid),
    )
    .unwrap();
    (store, m)
}

fn feature_rows(v: &[f32]) -> Vec<&[f32]> {
    v.chunks(FEATURES).collect()
}

fn input(points: &[f32], known: &[bool]) -> ContactRows {
    ContactRows {
        points: points.to_vec(),
        known: known.to_vec(),
        sites: None,
    }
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
    for &u in ContactUnknown::ALL {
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
    let out = m
        .forward(&store, &p, &tape, &input(&POINTS, &KNOWN))
        .unwrap();
    assert_eq!(out.shape(), &[3, FEATURES]);
    let out = out.value.to_vec().unwrap();
    let unknown = store.read("contact_module.unknown").unwrap();
    assert_eq!(feature_rows(&out)[1], unknown.as_slice());
    assert_ne!(feature_rows(&out)[0], unknown.as_slice());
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
    let out = m
        .forward(&store, &p, &tape, &input(&POINTS, &KNOWN))
        .unwrap();
    let values = out.value.to_vec().unwrap();
    let r = feature_rows(&values);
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
        .forward(&store, &p, &tape, &input(&POINTS, &[true, true, true]))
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
        .forward(&store, &p, &tape, &input(&POINTS[..6], &KNOWN))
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

/// The official placement: voxel ⌊u·15⌋ of the normalised position u, the
/// kernel (sum 1) cut at the grid's faces, Gaussians summed.
#[test]
fn site_heatmaps_place_and_sum_gaussians_as_the_official_code() {
    use latentact::model::contact_module::site_heatmaps;
    let vol = GRID * GRID * GRID;
    let at = |u: [f32; 3]| -> Vec<f32> {
        (0..3)
            .map(|a| RANGE.min[a] + u[a] * (RANGE.max[a] - RANGE.min[a]))
            .collect()
    };
    let idx = |x: usize, y: usize, z: usize| (z * GRID + y) * GRID + x;
    // u = 0.5 on every axis: voxel 7 (7.5 toward zero); inside, so sum 1.
    let mid = at([0.5, 0.5, 0.5]);
    let one = site_heatmaps(&RANGE, std::slice::from_ref(&mid));
    assert_eq!(one.len(), vol);
    let total: f32 = one.iter().sum();
    assert!((total - 1.0).abs() < 1e-5, "{total}");
    let peak = one.iter().cloned().fold(0.0f32, f32::max);
    assert_eq!(one[idx(7, 7, 7)], peak);
    // σ = 1 voxel: a face neighbour is exp(-1/2) of the peak.
    assert!((one[idx(8, 7, 7)] / peak - (-0.5f32).exp()).abs() < 1e-5);
    // Two sites at one point: twice the volume; the same list twice over
    // rows gives two equal rows.
    let two = site_heatmaps(&RANGE, &[[mid.clone(), mid.clone()].concat()]);
    common::assert_close(
        "two sites",
        &two,
        &one.iter().map(|v| 2.0 * v).collect::<Vec<_>>(),
        1e-7,
        1e-6,
    );
    // At the corner (u = 0) only the kernel's octant inside the grid is
    // added: each axis keeps offsets 0..=3, whose 1D weights are
    // (1 + e^-1/2 + e^-2 + e^-9/2) / (1 + 2(e^-1/2 + e^-2 + e^-9/2)).
    let corner = site_heatmaps(&RANGE, &[at([0.0, 0.0, 0.0])]);
    let e = |x: f32| (-x).exp();
    let half = (1.0 + e(0.5) + e(2.0) + e(4.5)) / (1.0 + 2.0 * (e(0.5) + e(2.0) + e(4.5)));
    let s: f32 = corner.iter().sum();
    assert!((s - half.powi(3)).abs() < 1e-5, "{s} vs {}", half.powi(3));
    // Far outside (u = -0.5: voxel -7) nothing lands; a row without sites
    // is all zeros.
    let out = site_heatmaps(&RANGE, &[at([-0.5, 0.5, 0.5]), Vec::new()]);
    assert!(out.iter().all(|&v| v == 0.0));
}

/// The official volume's sites are the true hand's contact vertices: on a
/// synthesised clip their centroid is the clip's contact point (which the
/// world computes from the same vertices), before and after the batch is
/// standardised; a row without contact has none.
#[test]
fn vertex_sites_are_the_contact_vertices_of_the_true_hand() {
    use latentact::data::Dataset;
    use latentact::model::inputs::{contact_rows, first_contact_frames, frame_has_contact};
    use latentact::model::normalizer::{NormOptions, Normalizer};
    use latentact::synth::{synthesize, SynthConfig, World};
    let ctx = common::ctx();
    let dir = std::env::temp_dir().join(format!("latentact-sites-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = SynthConfig {
        clips: 4,
        frames: 8,
        shard_size: 4,
        world: World::V2,
        ..SynthConfig::default()
    };
    let asset = latentact::mano::procedural::right_hand();
    synthesize(&ctx, &asset, &config, &dir, &mut |_| {}).unwrap();
    let data = Dataset::open(&dir).unwrap();
    let raw = data.batch(&[0, 1, 2, 3]);
    let mut store = ParamStore::new();
    let module = ContactModule::new(
        &ctx,
        &mut store,
        &mut HostRng::new(1),
        "contact_module",
        RANGE,
        (ContactUnknown::Features, ContactVolume::Vertices),
    )
    .unwrap();
    let norm = Normalizer::fit(&data, &[0, 1, 2, 3], NormOptions::default());
    let standardised = norm.batch(&raw);
    assert_ne!(standardised.trajectory, raw.trajectory);
    let frames: Vec<Option<usize>> = frame_has_contact(&raw)
        .into_iter()
        .enumerate()
        .map(|(i, k)| k.then_some(i))
        .collect();
    assert!(frames.iter().any(Option::is_some) && frames.iter().any(Option::is_none));
    for batch in [&raw, &standardised] {
        let rows = contact_rows(&ctx, batch, &frames, &module).unwrap();
        let sites = rows.sites.as_ref().unwrap();
        for (f, s) in frames.iter().zip(sites) {
            let Some(i) = *f else {
                assert!(s.is_empty());
                continue;
            };
            let k = s.len() / 3;
            let labelled = batch.contacts[i * 778..(i + 1) * 778]
                .iter()
                .filter(|&&c| c > 0.5)
                .count();
            assert_eq!(k, labelled, "frame {i}");
            for a in 0..3 {
                let mean = s.iter().skip(a).step_by(3).sum::<f32>() / k as f32;
                let want = batch.contact_points[i * 3 + a];
                assert!(
                    (mean - want).abs() < 1e-4,
                    "frame {i} axis {a}: {mean} vs {want}"
                );
            }
        }
    }
    // First-contact rows (what the Indexer, InterPred and the baselines read).
    let rows = contact_rows(&ctx, &raw, &first_contact_frames(&raw), &module).unwrap();
    assert_eq!(rows.sites.unwrap().len(), 4);
    let _ = std::fs::remove_dir_all(&dir);
}
