//! Diagnostic: writes one method's predictions on a part of a split, with
//! the ground truth beside them, to a safetensors file for offline analysis
//! (per-dimension errors, which inputs a model uses).
//!
//! cargo run --release --example dump_predictions -- DATA RUN_DIR METHOD PART OUT.safetensors
//! (METHOD: latentact, hctformer, action-mean, train-mean, nn-retrieval, intercode-recon;
//! RUN_DIR holds <model>/best.safetensors; the setting is forecast with hand.)

use std::collections::BTreeMap;
use std::path::PathBuf;

use latentact::data::Dataset;
use latentact::model::registry::build_predictor;
use latentact::model::{Conditioning, Predict, Preset, Setting, Variant};
use latentact::pipeline::{checkpoints_in, eval_clips, parse_method, parse_split};
use latentact::runtime::Context;
use latentact::tensor_io::{write_safetensors, HostTensor};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 5 {
        anyhow::bail!("usage: dump_predictions DATA RUN_DIR METHOD PART OUT.safetensors");
    }
    let data = Dataset::open(&PathBuf::from(&a[0]))?;
    let ckpts = checkpoints_in(&PathBuf::from(&a[1]));
    let method = parse_method(&a[2])?;
    let split = parse_split("task")?;
    let clips = eval_clips(&data, split, &a[3])?;
    let mut preset = Preset::small();
    preset.frames = data.frames();
    let ctx = Context::new()?;
    let mut p: Box<dyn Predict> = match method.lookup_key() {
        Some(k) => latentact::model::lookup::fit(&data, &data.split(split)?.train, k)?,
        None => build_predictor(&ctx, method, &preset, &data, &ckpts)?,
    };
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    let skinner =
        latentact::eval::HandSkinner::new(&ctx, &latentact::mano::procedural::right_hand())?;
    let (mut traj, mut logits, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    let (mut kp, mut kp_truth) = (Vec::new(), Vec::new());
    for batch in data.batches(&clips, 32, None, false) {
        // DUMP_ROLL_TARGETS=1: InterCode reads the trajectory and contacts of
        // the next clip in the batch (is the reconstruction using its codes?).
        let pred = if std::env::var("DUMP_ROLL_TARGETS").is_ok() {
            let mut rolled = batch.clone();
            let (tw, cw) = (
                batch.trajectory.len() / batch.len(),
                batch.contacts.len() / batch.len(),
            );
            rolled.trajectory.rotate_left(tw);
            rolled.contacts.rotate_left(cw);
            p.predict(&rolled, cond)?
        } else {
            p.predict(&batch, cond)?
        };
        kp.extend(skinner.skin(&pred.trajectory, "predicted")?.keypoints);
        kp_truth.extend(skinner.skin(&batch.trajectory, "truth")?.keypoints);
        traj.extend(pred.trajectory);
        logits.extend(pred.contact_logits);
        truth.extend(batch.trajectory);
    }
    let (n, t, d) = (clips.len(), data.frames(), data.dims());
    let f32t = |data: Vec<f32>, shape: Vec<usize>| HostTensor::F32 { shape, data };
    let mut out = BTreeMap::new();
    out.insert("trajectory".into(), f32t(traj, vec![n, t, d.pose]));
    out.insert("truth".into(), f32t(truth, vec![n, t, d.pose]));
    out.insert("keypoints".into(), f32t(kp, vec![n, t, 21, 3]));
    out.insert("keypoints_truth".into(), f32t(kp_truth, vec![n, t, 21, 3]));
    out.insert(
        "contact_logits".into(),
        f32t(logits, vec![n, t, d.vertices]),
    );
    out.insert(
        "clips".into(),
        HostTensor::U32 {
            shape: vec![n],
            data: clips,
        },
    );
    write_safetensors(&PathBuf::from(&a[4]), &out)
}
