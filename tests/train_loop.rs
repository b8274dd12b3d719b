//! The trainer on a real (small) model: the loss falls, best/last
//! checkpoints, history, loss.csv and loss.png are written; a resumed run
//! (from an epoch boundary and from inside an epoch) ends with exactly the
//! parameters and loss history of an uninterrupted one; a NaN or an
//! exploding loss stops the run with `Diverged` and leaves the last good
//! checkpoint intact.

mod common;
mod fixture;

use std::collections::BTreeMap;
use std::path::Path;

use fixture::{scratch, write_dataset, Fixture, Poisoned};
use latentact::checkpoint;
use latentact::data::{Dataset, SplitKind};
use latentact::model::Stage;
use latentact::optim::AdamWConfig;
use latentact::train::{self, Diverged, DivergenceGuard, LossHistory, TrainConfig};

fn config(out: &Path, epochs: u64) -> TrainConfig {
    let mut c = TrainConfig::new(out);
    c.epochs = epochs;
    c.batch_size = 8;
    c.adamw = AdamWConfig {
        lr: 3e-3,
        ..AdamWConfig::default()
    };
    c.seed = 11;
    c.progress = false;
    c
}

fn parts(data: &Dataset) -> (Vec<u32>, Vec<u32>) {
    let s = data.split(SplitKind::Task).unwrap();
    (s.train.clone(), s.val.clone())
}

fn snapshot(stage: &dyn Stage) -> BTreeMap<String, Vec<f32>> {
    stage
        .params()
        .tensors
        .iter()
        .map(|(n, t)| (n.clone(), t.to_vec().unwrap()))
        .collect()
}

#[test]
fn loss_falls_and_files_are_written() {
    let ctx = common::ctx();
    let dir = scratch("falls");
    let data = write_dataset(&dir.join("data"), 40);
    let (tr, va) = parts(&data);
    assert!(
        tr.len() >= 16 && !va.is_empty(),
        "split {} / {}",
        tr.len(),
        va.len()
    );
    let mut model = Fixture::new(&ctx, 1);
    let out = dir.join("run");
    let untrained = train::validate(&mut model, &data, &va, 8).unwrap().total;
    let s = train::train(&mut model, &data, &tr, &va, &config(&out, 8)).unwrap();
    let per_epoch = tr.len().div_ceil(8) as u64;
    assert_eq!(s.steps, 8 * per_epoch);
    assert_eq!(s.history.val.len(), 8);
    let first = untrained;
    let last = s.history.val.last().unwrap().total;
    let first_train = s.history.train[0].total;
    let last_train = s.history.train.last().unwrap().total;
    eprintln!("val {first} -> {last}, train {first_train} -> {last_train}");
    assert!(
        last < 0.9 * first,
        "val loss should fall: {first} -> {last}"
    );
    assert!(last_train < 0.7 * first_train, "train loss should fall");
    for f in [
        "best.safetensors",
        "last.safetensors",
        "history.json",
        "loss.csv",
        "loss.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let info =
        checkpoint::load(&out.join("last.safetensors"), &model.params().tensors, None).unwrap();
    assert_eq!(info.step, s.steps);
    assert_eq!(info.extra["model"], "fixture");
    assert_eq!(info.extra["epoch"], "8");
    assert_eq!(info.extra["dataset_hash"], train::dataset_hash(&data));
    let best = s.best.unwrap();
    let best_min = s
        .history
        .val
        .iter()
        .map(|v| v.total)
        .fold(f32::MAX, f32::min);
    assert_eq!(best.1, best_min);
    let csv = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "step,epoch,lr,train_total,train_pose,train_contact,val_total"
    );
    assert_eq!(lines.clone().count() as u64, s.steps);
    let with_val = lines.filter(|l| !l.ends_with(',')).count();
    assert_eq!(with_val, 8, "one val total per epoch");
    let png = std::fs::read(out.join("loss.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let decoded = png::Decoder::new(std::io::Cursor::new(png))
        .read_info()
        .unwrap();
    assert_eq!((decoded.info().width, decoded.info().height), (720, 400));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_continues_exactly() {
    let ctx = common::ctx();
    let dir = scratch("resume");
    let data = write_dataset(&dir.join("data"), 24);
    let (tr, va) = parts(&data);

    let mut straight = Fixture::new(&ctx, 5);
    let a = train::train(&mut straight, &data, &tr, &va, &config(&dir.join("a"), 4)).unwrap();

    // Interrupted at an epoch boundary, resumed into a differently
    // initialised model.
    let mut first = Fixture::new(&ctx, 5);
    train::train(&mut first, &data, &tr, &va, &config(&dir.join("b"), 2)).unwrap();
    let mut resumed = Fixture::new(&ctx, 77);
    let mut c = config(&dir.join("b"), 4);
    c.resume = true;
    let b = train::train(&mut resumed, &data, &tr, &va, &c).unwrap();
    assert_eq!(b.steps, a.steps);
    assert_eq!(
        snapshot(&straight),
        snapshot(&resumed),
        "params after epoch-boundary resume"
    );
    assert_eq!(a.history, b.history, "loss history after resume");

    // Interrupted inside an epoch by a step limit.
    let mut part = Fixture::new(&ctx, 5);
    let mut c = config(&dir.join("c"), 4);
    let per_epoch = tr.len().div_ceil(8) as u64;
    assert!(per_epoch >= 2);
    c.max_steps = Some(per_epoch + 1);
    let s = train::train(&mut part, &data, &tr, &va, &c).unwrap();
    assert_eq!(s.stop, train::StopReason::StepLimit);
    let mut resumed = Fixture::new(&ctx, 78);
    let mut c = config(&dir.join("c"), 4);
    c.resume = true;
    let cs = train::train(&mut resumed, &data, &tr, &va, &c).unwrap();
    assert_eq!(cs.steps, a.steps);
    assert_eq!(
        snapshot(&straight),
        snapshot(&resumed),
        "params after mid-epoch resume"
    );
    let totals = |h: &LossHistory| h.train.iter().map(|r| r.total).collect::<Vec<_>>();
    assert_eq!(totals(&a.history), totals(&cs.history));

    // A resume against another batch size is refused with the reason.
    let mut c = config(&dir.join("c"), 5);
    c.resume = true;
    c.batch_size = 4;
    let err = train::train(&mut Fixture::new(&ctx, 1), &data, &tr, &va, &c).unwrap_err();
    assert!(format!("{err:#}").contains("batch_size = 8"), "{err:#}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn divergence_stops_cleanly_and_keeps_the_last_good_checkpoint() {
    let ctx = common::ctx();
    let dir = scratch("nan");
    let data = write_dataset(&dir.join("data"), 24);
    let (tr, va) = parts(&data);
    let per_epoch = tr.len().div_ceil(8) as u64;
    let out = dir.join("run");
    let mut model = Poisoned {
        inner: Fixture::new(&ctx, 2),
        at: 2 * per_epoch + 1,
        value: f32::NAN,
        calls: 0,
    };
    let err = train::train(&mut model, &data, &tr, &va, &config(&out, 5)).unwrap_err();
    let d = err.downcast_ref::<Diverged>().expect("a Diverged error");
    assert_eq!(d.step, 2 * per_epoch + 1);
    assert!(d.total.is_nan());
    let msg = err.to_string();
    assert!(
        msg.contains("diverged at step") && msg.contains("last.safetensors"),
        "{msg}"
    );
    // The checkpoint on disk is the one of epoch 2, finite, and loads.
    let fresh = Fixture::new(&ctx, 9);
    let info =
        checkpoint::load(&out.join("last.safetensors"), &fresh.params().tensors, None).unwrap();
    assert_eq!(info.step, 2 * per_epoch);
    for (name, t) in &fresh.params().tensors {
        assert!(
            t.to_vec().unwrap().iter().all(|v| v.is_finite()),
            "{name} not finite"
        );
    }
    let h = LossHistory::read(&out.join("history.json")).unwrap();
    assert_eq!(h.train.len() as u64, 2 * per_epoch);

    // An exploding (finite) loss trips the running-median test.
    let out = dir.join("explode");
    let mut model = Poisoned {
        inner: Fixture::new(&ctx, 2),
        at: per_epoch + 2,
        value: 1e6,
        calls: 0,
    };
    let mut c = config(&out, 5);
    c.divergence = DivergenceGuard {
        factor: 50.0,
        window: 20,
        warmup: 3,
    };
    let err = train::train(&mut model, &data, &tr, &va, &c).unwrap_err();
    let d = err.downcast_ref::<Diverged>().expect("a Diverged error");
    assert_eq!(d.step, per_epoch + 2);
    assert!(d.median.is_some(), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn patience_stops_on_a_validation_plateau() {
    let ctx = common::ctx();
    let dir = scratch("plateau");
    let data = write_dataset(&dir.join("data"), 24);
    let (tr, va) = parts(&data);
    let per_epoch = tr.len().div_ceil(8) as u64;
    // A rate far below f32 resolution: the parameters, hence the
    // validation loss, never change, so only the first validation is a best.
    let mut c = config(&dir.join("p"), 50);
    c.adamw.lr = 1e-30;
    c.patience = Some(2);
    let s = train::train(&mut Fixture::new(&ctx, 3), &data, &tr, &va, &c).unwrap();
    assert_eq!(s.stop, train::StopReason::Plateau);
    assert_eq!(
        s.epochs_done, 3,
        "one best, then two validations without one"
    );
    assert_eq!(s.steps, 3 * per_epoch);
    assert_eq!(s.best.map(|b| b.0), Some(per_epoch));

    // Training that improves every epoch runs all its epochs.
    let mut c = config(&dir.join("q"), 3);
    c.patience = Some(1);
    let s = train::train(&mut Fixture::new(&ctx, 3), &data, &tr, &va, &c).unwrap();
    assert_eq!(s.stop, train::StopReason::Epochs, "{:?}", s.history.val);
    let _ = std::fs::remove_dir_all(&dir);
}
