//! The data engine (paper §3.4): contacts of a flat hand facing the camera
//! against object masks with known answers (the index fingertip, nothing, the
//! whole image), the contact point, seeded boundary jitter, and
//! `latentact data contacts` end to end with its errors.

mod common;

use std::collections::BTreeMap;
use std::process::Command;

use latentact::data::engine::{
    dilate, in_dilated, jitter_radius, ClipContacts, ClipInput, DataEngine, EngineConfig,
    MANO_PARAMS,
};
use latentact::mano::procedural::right_hand;
use latentact::ops::lbs::{NUM_BETAS, NUM_JOINTS, NUM_VERTS, POSE_DIM};
use latentact::render::{Camera, Intrinsics};
use safetensors::{Dtype, SafeTensors};

const SIZE: u32 = 256;
/// Index finger joints in MANO order (index1-3); index3 is the distal one.
const INDEX_JOINTS: [usize; 3] = [1, 2, 3];
/// Contact points are means of f32 vertices accumulated in f64.
const POINT_ATOL: f32 = 1e-6;

fn intrinsics(size: u32) -> Intrinsics {
    Intrinsics::centred(size as f32 * 1.5, size, size)
}

/// The flat hand with its palm towards the camera (MANO's palm normal −y
/// turned to −z by +90° about x), its centroid 40 cm in front of the camera.
/// Returns (pose, betas, trans) of `frames` identical frames.
fn flat_hand_facing_camera(engine: &DataEngine, frames: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut pose = vec![0.0f32; POSE_DIM];
    pose[0] = std::f32::consts::FRAC_PI_2;
    let betas = vec![0.0f32; NUM_BETAS];
    let v = engine.skin(&pose, &betas, &[0.0; 3]).unwrap();
    let mut c = [0.0f32; 3];
    for p in v.chunks(3) {
        for k in 0..3 {
            c[k] += p[k] / NUM_VERTS as f32;
        }
    }
    let trans = [-c[0], -c[1], 0.4 - c[2]];
    (
        pose.repeat(frames),
        betas.repeat(frames),
        trans.repeat(frames),
    )
}

fn dominant_joint(weights: &[f32], v: usize) -> usize {
    let row = &weights[v * NUM_JOINTS..(v + 1) * NUM_JOINTS];
    (0..NUM_JOINTS)
        .max_by(|&a, &b| row[a].total_cmp(&row[b]))
        .unwrap()
}

fn pixel(camera: &Camera, p: &[f32]) -> (u32, u32) {
    let [u, v, _] = camera.project(glam::Vec3::new(p[0], p[1], p[2])).unwrap();
    camera.pixel_of(u, v).unwrap()
}

fn rect_mask(size: u32, (x0, y0, x1, y1): (u32, u32, u32, u32)) -> Vec<u8> {
    let mut m = vec![0u8; (size * size) as usize];
    for y in y0..=y1 {
        for x in x0..=x1 {
            m[(y * size + x) as usize] = 1;
        }
    }
    m
}

struct FingertipScene {
    vertices: Vec<f32>,
    weights: Vec<f32>,
    camera: Camera,
    rect: (u32, u32, u32, u32),
    out: ClipContacts,
}

/// One frame; the object mask is the bounding rectangle of the projected
/// distal index phalanx shrunk by jitter_max + 1 pixels, so even dilated it
/// stays inside the index finger's image region.
fn fingertip_scene() -> FingertipScene {
    let ctx = common::ctx();
    let asset = right_hand();
    let engine = DataEngine::new(&ctx, &asset).unwrap();
    let (pose, betas, trans) = flat_hand_facing_camera(&engine, 1);
    let vertices = engine.skin(&pose, &betas, &trans).unwrap();
    let weights = asset.arrays.weights.clone();
    let camera = Camera::new(intrinsics(SIZE), glam::Mat4::IDENTITY).unwrap();
    let config = EngineConfig {
        jitter_min: 1,
        jitter_max: 2,
        seed: 7,
        ..EngineConfig::default()
    };
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for v in 0..NUM_VERTS {
        if dominant_joint(&weights, v) == 3 {
            let (x, y) = pixel(&camera, &vertices[v * 3..v * 3 + 3]);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    let m = config.jitter_max + 1;
    assert!(
        x1 - x0 > 2 * m + 2 && y1 - y0 > 2 * m + 2,
        "fingertip too small: {x0}..{x1} x {y0}..{y1}"
    );
    let rect = (x0 + m, y0 + m, x1 - m, y1 - m);
    let out = engine
        .contacts(
            &ClipInput {
                pose: &pose,
                betas: &betas,
                trans: &trans,
                intrinsics: intrinsics(SIZE),
                object_mask: &rect_mask(SIZE, rect),
            },
            &config,
        )
        .unwrap();
    FingertipScene {
        vertices,
        weights,
        camera,
        rect,
        out,
    }
}

#[test]
fn fingertip_mask_labels_visible_index_vertices_only() {
    let s = fingertip_scene();
    let in_rect = |v: usize| {
        let (x, y) = pixel(&s.camera, &s.vertices[v * 3..v * 3 + 3]);
        let (x0, y0, x1, y1) = s.rect;
        (x0..=x1).contains(&x) && (y0..=y1).contains(&y)
    };
    let (mut labelled, mut hidden_under_mask, mut visible_under_mask) = (0, 0, 0);
    for v in 0..NUM_VERTS {
        let contact = s.out.contacts[v] == 1;
        let visible = s.out.visible[v] == 1;
        if contact {
            labelled += 1;
            assert!(visible, "vertex {v} is labelled but not visible");
            let j = dominant_joint(&s.weights, v);
            assert!(
                INDEX_JOINTS.contains(&j),
                "vertex {v} (joint {j}) is labelled"
            );
        }
        if in_rect(v) {
            if visible {
                visible_under_mask += 1;
                assert!(
                    contact,
                    "visible vertex {v} under the object mask is not labelled"
                );
            } else {
                hidden_under_mask += 1;
                assert!(!contact);
            }
        }
    }
    // The finger's back side lies under the mask too: the test can fail.
    assert!(
        hidden_under_mask >= 3,
        "{hidden_under_mask} back-side vertices under the mask"
    );
    assert!(visible_under_mask >= 3 && labelled >= visible_under_mask);
    assert_eq!(s.out.has_contact, vec![1]);
    assert!((1..=2).contains(&s.out.jitter_radius[0]));
}

#[test]
fn contact_point_is_the_centroid_of_contact_vertices() {
    let s = fingertip_scene();
    let mut c = [0.0f64; 3];
    let mut n = 0;
    for v in 0..NUM_VERTS {
        if s.out.contacts[v] == 1 {
            for (ck, &x) in c.iter_mut().zip(&s.vertices[v * 3..v * 3 + 3]) {
                *ck += x as f64;
            }
            n += 1;
        }
    }
    let want: Vec<f32> = c.iter().map(|&x| (x / n as f64) as f32).collect();
    common::assert_close(
        "contact point",
        &s.out.contact_points,
        &want,
        POINT_ATOL,
        0.0,
    );
    // It lies on the index fingertip, not at the hand's centroid (0, 0, 0.4).
    assert!(want[0].abs() > 0.03, "{want:?}");
}

#[test]
fn empty_mask_or_hidden_hand_give_no_contacts_and_full_mask_labels_the_visible_vertices() {
    let ctx = common::ctx();
    let engine = DataEngine::new(&ctx, &right_hand()).unwrap();
    let size = 128;
    let (pose, betas, mut trans) = flat_hand_facing_camera(&engine, 3);
    let pixels = (size * size) as usize;
    // Frame 0 empty, frame 1 the whole image, frame 2 the whole image with
    // the hand behind the camera.
    let mut mask = vec![0u8; 3 * pixels];
    mask[pixels..].fill(1);
    trans[8] -= 0.8;
    let out = engine
        .contacts(
            &ClipInput {
                pose: &pose,
                betas: &betas,
                trans: &trans,
                intrinsics: intrinsics(size),
                object_mask: &mask,
            },
            &EngineConfig::default(),
        )
        .unwrap();
    assert_eq!(out.has_contact, vec![0, 1, 0]);
    assert!(out.visible[2 * NUM_VERTS..].iter().all(|&v| v == 0));
    assert_eq!(&out.contact_points[6..], &[0.0; 3]);
    assert!(out.contacts[..NUM_VERTS].iter().all(|&c| c == 0));
    assert_eq!(&out.contact_points[..3], &[0.0; 3]);
    assert_eq!(&out.contacts[NUM_VERTS..], &out.visible[NUM_VERTS..]);
    assert!(out.contact_points.iter().all(|v| v.is_finite()));
    // Both frames see the same hand; a flat hand shows about half its vertices.
    assert_eq!(
        &out.visible[..NUM_VERTS],
        &out.visible[NUM_VERTS..2 * NUM_VERTS]
    );
    let seen = out.visible[NUM_VERTS..2 * NUM_VERTS]
        .iter()
        .filter(|&&v| v == 1)
        .count();
    assert!(
        (NUM_VERTS / 4..3 * NUM_VERTS / 4).contains(&seen),
        "{seen} visible"
    );
}

#[test]
fn dilation_and_jitter_are_deterministic_by_seed() {
    // A single pixel dilated by discs of radius 1 and 2: 5 and 13 pixels.
    let (w, h) = (7, 7);
    let mut m = vec![false; w * h];
    m[3 * w + 3] = true;
    assert_eq!(dilate(&m, w, h, 0), m);
    assert_eq!(dilate(&m, w, h, 1).iter().filter(|&&b| b).count(), 5);
    let d2 = dilate(&m, w, h, 2);
    assert_eq!(d2.iter().filter(|&&b| b).count(), 13);
    assert!(d2[3 * w + 1] && !d2[w + 1]);
    // Clipped at the border.
    let mut corner = vec![false; w * h];
    corner[0] = true;
    assert_eq!(dilate(&corner, w, h, 1).iter().filter(|&&b| b).count(), 3);

    // The per-pixel query agrees with the dilated image.
    let (w, h) = (23, 17);
    let sparse: Vec<bool> = common::rand_vec(w * h, 9)
        .iter()
        .map(|&v| v > 0.9)
        .collect();
    assert!(sparse.iter().any(|&b| b) && !sparse.iter().all(|&b| b));
    for r in 0..5 {
        let d = dilate(&sparse, w, h, r);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(
                    in_dilated(&sparse, w, h, x, y, r),
                    d[y * w + x],
                    "r {r} at ({x}, {y})"
                );
            }
        }
    }

    let radii = |seed| -> Vec<u32> { (0..64).map(|f| jitter_radius(seed, f, 1, 3)).collect() };
    assert_eq!(radii(5), radii(5));
    assert_ne!(radii(5), radii(6));
    for r in 1..=3 {
        assert!(radii(5).contains(&r), "radius {r} never drawn");
    }

    // Same seed, same labels; the radius moves the labelled boundary.
    let ctx = common::ctx();
    let engine = DataEngine::new(&ctx, &right_hand()).unwrap();
    let size = 96;
    let frames = 3;
    let (pose, betas, trans) = flat_hand_facing_camera(&engine, frames);
    // The left half of the image: its edge crosses the hand.
    let mut one = vec![0u8; (size * size) as usize];
    for y in 0..size {
        for x in 0..size / 2 {
            one[(y * size + x) as usize] = 1;
        }
    }
    let mask = one.repeat(frames);
    let clip = ClipInput {
        pose: &pose,
        betas: &betas,
        trans: &trans,
        intrinsics: intrinsics(size),
        object_mask: &mask,
    };
    let run = |min, max, seed| {
        let config = EngineConfig {
            jitter_min: min,
            jitter_max: max,
            seed,
            ..EngineConfig::default()
        };
        engine.contacts(&clip, &config).unwrap()
    };
    let a = run(0, 6, 11);
    assert_eq!(a, run(0, 6, 11));
    let count = |o: &ClipContacts, f: usize| {
        o.contacts[f * NUM_VERTS..(f + 1) * NUM_VERTS]
            .iter()
            .filter(|&&c| c == 1)
            .count()
    };
    let (narrow, wide) = (run(0, 0, 0), run(6, 6, 0));
    assert!(
        count(&wide, 0) > count(&narrow, 0),
        "dilation adds contacts"
    );
    for f in 0..frames {
        assert_eq!(a.jitter_radius[f], jitter_radius(11, f, 0, 6));
    }

    let bad = EngineConfig {
        jitter_min: 3,
        jitter_max: 1,
        ..EngineConfig::default()
    };
    let err = engine.contacts(&clip, &bad).unwrap_err().to_string();
    assert!(err.contains("[3, 1]"), "{err}");
    let short = ClipInput {
        object_mask: &mask[..mask.len() - 1],
        ..clip
    };
    let err = engine
        .contacts(&short, &EngineConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("object_mask") && err.contains("[T, 96, 96]"),
        "{err}"
    );
}

// ---- CLI ----------------------------------------------------------------

fn latentact() -> Command {
    Command::new(env!("CARGO_BIN_EXE_latentact"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("latentact-data-engine-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

enum Raw {
    F32(Vec<usize>, Vec<f32>),
    U8(Vec<usize>, Vec<u8>),
}

fn write_raw(path: &std::path::Path, tensors: &BTreeMap<&str, Raw>) {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(name, t)| {
            let view = match t {
                Raw::F32(s, d) => safetensors::tensor::TensorView::new(
                    Dtype::F32,
                    s.clone(),
                    bytemuck::cast_slice(d),
                ),
                Raw::U8(s, d) => safetensors::tensor::TensorView::new(Dtype::U8, s.clone(), d),
            }
            .unwrap();
            (name.to_string(), view)
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

/// Breaks a valid clip in one way.
type Edit<'a> = Box<dyn Fn(&mut BTreeMap<&str, Raw>) + 'a>;

fn run_contacts(clip: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    latentact()
        .args(["data", "contacts", "--clip"])
        .arg(clip)
        .arg("--out")
        .arg(out)
        .args(["--seed", "3"])
        .output()
        .unwrap()
}

#[test]
fn cli_labels_a_clip_and_reports_bad_inputs() {
    let ctx = common::ctx();
    let engine = DataEngine::new(&ctx, &right_hand()).unwrap();
    let (size, t) = (64u32, 2usize);
    let (pose, betas, trans) = flat_hand_facing_camera(&engine, t);
    let k = intrinsics(size);
    let pixels = (size * size) as usize;
    let mut mask = vec![0u8; t * pixels];
    mask[pixels..pixels + pixels / 2].fill(1); // frame 1: top half
    let mut clip = BTreeMap::new();
    clip.insert("pose", Raw::F32(vec![t, POSE_DIM], pose.clone()));
    clip.insert("betas", Raw::F32(vec![t, NUM_BETAS], betas.clone()));
    clip.insert("trans", Raw::F32(vec![t, 3], trans.clone()));
    clip.insert(
        "intrinsics",
        Raw::F32(vec![4], vec![k.fx, k.fy, k.cx, k.cy]),
    );
    clip.insert(
        "object_mask",
        Raw::U8(vec![t, size as usize, size as usize], mask.clone()),
    );
    let (inp, out) = (scratch("clip.safetensors"), scratch("contacts.safetensors"));
    write_raw(&inp, &clip);
    let res = run_contacts(&inp, &out);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );

    let want = engine
        .contacts(
            &ClipInput {
                pose: &pose,
                betas: &betas,
                trans: &trans,
                intrinsics: k,
                object_mask: &mask,
            },
            &EngineConfig {
                seed: 3,
                ..EngineConfig::default()
            },
        )
        .unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let contacts = st.tensor("contacts").unwrap();
    assert_eq!(
        (contacts.dtype(), contacts.shape()),
        (Dtype::U8, &[t, NUM_VERTS][..])
    );
    assert_eq!(contacts.data(), &want.contacts[..]);
    let has = st.tensor("has_contact").unwrap();
    assert_eq!((has.dtype(), has.shape()), (Dtype::U8, &[t][..]));
    assert_eq!(has.data(), &[0, 1]);
    let points = st.tensor("contact_points").unwrap();
    assert_eq!((points.dtype(), points.shape()), (Dtype::F32, &[t, 3][..]));
    let got: Vec<f32> = bytemuck::pod_collect_to_vec(points.data());
    assert_eq!(got, want.contact_points);

    // The packed form [T, 61] with [6] intrinsics gives the same file.
    let mut packed = Vec::new();
    for f in 0..t {
        packed.extend_from_slice(&pose[f * POSE_DIM..(f + 1) * POSE_DIM]);
        packed.extend_from_slice(&betas[f * NUM_BETAS..(f + 1) * NUM_BETAS]);
        packed.extend_from_slice(&trans[f * 3..(f + 1) * 3]);
    }
    let mut clip2 = BTreeMap::new();
    clip2.insert("mano", Raw::F32(vec![t, MANO_PARAMS], packed));
    let k6 = vec![k.fx, k.fy, k.cx, k.cy, size as f32, size as f32];
    clip2.insert("intrinsics", Raw::F32(vec![6], k6));
    clip2.insert(
        "object_mask",
        Raw::U8(vec![t, size as usize, size as usize], mask.clone()),
    );
    let (inp2, out2) = (
        scratch("clip2.safetensors"),
        scratch("contacts2.safetensors"),
    );
    write_raw(&inp2, &clip2);
    let res = run_contacts(&inp2, &out2);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert_eq!(std::fs::read(&out2).unwrap(), bytes);

    // Errors: each names the tensor and the shapes; no output is written.
    let s = size as usize;
    let cases: Vec<(&str, Edit<'_>, &[&str])> = vec![
        (
            "missing mask",
            Box::new(|c| {
                c.remove("object_mask");
            }),
            &["missing tensor \"object_mask\""],
        ),
        (
            "missing pose",
            Box::new(|c| {
                c.remove("pose");
            }),
            &["missing tensor \"pose\"", "\"mano\""],
        ),
        (
            "pose width",
            Box::new(|c| {
                c.insert("pose", Raw::F32(vec![t, 45], vec![0.0; t * 45]));
            }),
            &["\"pose\"", "[2, 45]", "[T, 48]"],
        ),
        (
            "trans rows",
            Box::new(|c| {
                c.insert("trans", Raw::F32(vec![1, 3], vec![0.0; 3]));
            }),
            &["\"trans\"", "[1, 3]", "[2, 3]"],
        ),
        (
            "mask frames",
            Box::new(move |c| {
                c.insert("object_mask", Raw::U8(vec![3, s, s], vec![0; 3 * s * s]));
            }),
            &["\"object_mask\"", "[3, 64, 64]", "[2, H, W]"],
        ),
        (
            "float mask",
            Box::new(move |c| {
                c.insert("object_mask", Raw::F32(vec![t, s, s], vec![0.0; t * s * s]));
            }),
            &["\"object_mask\"", "integers"],
        ),
        (
            "intrinsics size",
            Box::new(|c| {
                c.insert(
                    "intrinsics",
                    Raw::F32(vec![6], vec![96.0, 96.0, 31.5, 31.5, 80.0, 64.0]),
                );
            }),
            &["80x64", "64x64"],
        ),
        (
            "intrinsics shape",
            Box::new(|c| {
                c.insert("intrinsics", Raw::F32(vec![3], vec![1.0; 3]));
            }),
            &["\"intrinsics\"", "[3]", "[4]"],
        ),
    ];
    for (what, edit, needles) in cases {
        let mut bad = BTreeMap::new();
        bad.insert("pose", Raw::F32(vec![t, POSE_DIM], pose.clone()));
        bad.insert("betas", Raw::F32(vec![t, NUM_BETAS], betas.clone()));
        bad.insert("trans", Raw::F32(vec![t, 3], trans.clone()));
        bad.insert(
            "intrinsics",
            Raw::F32(vec![4], vec![k.fx, k.fy, k.cx, k.cy]),
        );
        bad.insert("object_mask", Raw::U8(vec![t, s, s], mask.clone()));
        edit(&mut bad);
        let (bi, bo) = (scratch("bad.safetensors"), scratch("bad_out.safetensors"));
        write_raw(&bi, &bad);
        let res = run_contacts(&bi, &bo);
        let err = String::from_utf8_lossy(&res.stderr);
        assert!(!res.status.success(), "{what}: succeeded");
        for n in needles {
            assert!(err.contains(n), "{what}: {n:?} not in {err}");
        }
        assert!(!bo.exists(), "{what}: wrote output");
    }
}

/// Time per frame at 256x256 (`cargo test --release --test data_engine -- --ignored --nocapture`).
#[test]
#[ignore]
fn time_per_frame_256() {
    let ctx = common::ctx();
    let engine = DataEngine::new(&ctx, &right_hand()).unwrap();
    let t = 30;
    let (pose, betas, trans) = flat_hand_facing_camera(&engine, t);
    let mask = rect_mask(SIZE, (60, 60, 200, 200)).repeat(t);
    let clip = ClipInput {
        pose: &pose,
        betas: &betas,
        trans: &trans,
        intrinsics: intrinsics(SIZE),
        object_mask: &mask,
    };
    engine.contacts(&clip, &EngineConfig::default()).unwrap();
    let start = std::time::Instant::now();
    engine.contacts(&clip, &EngineConfig::default()).unwrap();
    let per = start.elapsed().as_secs_f64() / t as f64;
    println!(
        "data engine at {SIZE}x{SIZE}: {:.2} ms per frame ({t} frames)",
        per * 1e3
    );
}

/// With the object's depth known, the object in front hides the hand (no
/// contact) and the object behind it only touches the hand along the
/// silhouette: contacts are the band the jitter spreads over the boundary,
/// a strict subset of the visible vertices the depth-free engine labels.
#[test]
fn object_depth_makes_hand_and_object_occlude_each_other() {
    let ctx = common::ctx();
    let engine = DataEngine::new(&ctx, &right_hand()).unwrap();
    let size = 256u32;
    let pixels = (size * size) as usize;
    let (pose, betas, trans) = flat_hand_facing_camera(&engine, 2);
    let vertices = engine.skin(&pose, &betas, &trans).unwrap();
    let mask = vec![1u8; 2 * pixels];
    let mut depth = vec![0.3f32; 2 * pixels];
    depth[pixels..].fill(0.6);
    let config = EngineConfig {
        jitter_min: 2,
        jitter_max: 2,
        ..EngineConfig::default()
    };
    let k = intrinsics(size);
    let occluded = engine
        .contacts_of_vertices_occluded(&vertices, k, &mask, Some(&depth), &config)
        .unwrap();
    let plain = engine
        .contacts_of_vertices(&vertices, k, &mask, &config)
        .unwrap();
    assert_eq!(
        occluded.has_contact,
        vec![0, 1],
        "object in front, then behind"
    );
    assert!(occluded.contacts[..NUM_VERTS].iter().all(|&c| c == 0));
    let band: usize = occluded.contacts[NUM_VERTS..]
        .iter()
        .map(|&c| c as usize)
        .sum();
    let all: usize = plain.contacts[NUM_VERTS..]
        .iter()
        .map(|&c| c as usize)
        .sum();
    assert!(
        band > 10 && band < all,
        "band {band} of {all} visible vertices"
    );
    for v in 0..NUM_VERTS {
        let o = occluded.contacts[NUM_VERTS + v];
        assert!(
            o <= plain.contacts[NUM_VERTS + v],
            "vertex {v} only in the band"
        );
    }
    // The visible vertex nearest the middle of the palm is far from the
    // silhouette: in contact without occlusion, not with it.
    let frame = &vertices[NUM_VERTS * 3..];
    let mid = frame
        .chunks(3)
        .fold([0.0f32; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    let mid = mid.map(|c| c / NUM_VERTS as f32);
    let centre = (0..NUM_VERTS)
        .filter(|&v| plain.visible[NUM_VERTS + v] == 1)
        .min_by(|&a, &b| {
            let d = |v: usize| {
                (0..2)
                    .map(|k| (frame[v * 3 + k] - mid[k]).powi(2))
                    .sum::<f32>()
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    assert_eq!(plain.contacts[NUM_VERTS + centre], 1);
    assert_eq!(
        occluded.contacts[NUM_VERTS + centre],
        0,
        "palm centre {centre}"
    );
    let mut bad = depth.clone();
    bad.pop();
    let err = engine
        .contacts_of_vertices_occluded(&vertices, k, &mask, Some(&bad), &config)
        .unwrap_err()
        .to_string();
    assert!(err.contains("object_depth"), "{err}");
}
