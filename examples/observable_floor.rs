//! Diagnostic: how much of a clip's motion no input can show. Re-simulates
//! each clip of a part with everything observable kept and its hidden
//! per-clip draws (`synth::world::HiddenDraws`: betas, finger offsets,
//! amplitude, yaw, tilt, wobble; on world v2 also its grasp, motion variant,
//! phase timing and label noise) at their means (v2's choices as drawn), or
//! drawn again K times and averaged (the conditional mean given every
//! observable, by Monte Carlo),
//! then scores that as a prediction of the clip. A predictor that knew
//! every observable exactly would score about these figures; the per-action
//! lookup is printed beside them on the same clips.
//!
//! cargo run --release --example observable_floor -- DATA SEED PART [K]
//! (DATA: a `latentact data synth` world made with --seed SEED and the
//! procedural hand; PART: train, val or test of the task split.)

use std::path::PathBuf;

use latentact::data::Dataset;
use latentact::metrics::pose::PoseMetrics;
use latentact::model::{Conditioning, Setting, Variant};
use latentact::pipeline::{eval_clips, parse_method, parse_split};
use latentact::runtime::Context;
use latentact::synth::{HiddenDraws, WorldSimulator};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 3 && a.len() != 4 {
        anyhow::bail!("usage: observable_floor DATA SEED PART [K]");
    }
    let k: u64 = a.get(3).map(|s| s.parse()).transpose()?.unwrap_or(16);
    let data = Dataset::open(&PathBuf::from(&a[0]))?;
    let seed: u64 = a[1].parse()?;
    let split = parse_split("task")?;
    let clips = eval_clips(&data, split, &a[2])?;
    let ctx = Context::new()?;
    let asset = latentact::mano::procedural::right_hand();
    let mut sim = WorldSimulator::new(&ctx, &asset, data.frames())?;
    if let Some(w) = data.manifest.metadata.get("world") {
        sim.world = latentact::synth::World::parse(w)?;
    }
    println!("world {}", sim.world);
    let skinner = latentact::eval::HandSkinner::new(&ctx, &asset)?;
    let batch = data.batch(&clips);
    let truth = &batch.trajectory;
    let gt = skinner.skin(truth, "truth")?.keypoints;
    let t = data.frames();
    let pose = data.dims().pose;
    let score = |name: &str, traj: &[f32]| -> anyhow::Result<()> {
        let kp = skinner.skin(traj, name)?.keypoints;
        let mut m = PoseMetrics::new();
        m.add_host(&kp, &gt, &[clips.len(), t, 21, 3])?;
        println!(
            "{name:>36}: MPJPE {:.2} PA-MPJPE {:.2} cm",
            m.mpjpe_cm(),
            m.pa_mpjpe_cm()
        );
        Ok(())
    };
    let twins = |sim: &WorldSimulator| -> anyhow::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(truth.len());
        for &c in &clips {
            out.extend(sim.simulate(seed, c as u64)?.clip.trajectory);
        }
        Ok(out)
    };
    let same = twins(&sim)?;
    let max_diff = same
        .iter()
        .zip(truth)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    println!("re-simulated clips against the data: max |diff| {max_diff:.2e}");
    if max_diff > 1e-4 {
        anyhow::bail!("{} was not made with seed {seed} and this world", a[0]);
    }
    sim.hidden = HiddenDraws::AtMean;
    let twin = twins(&sim)?;
    score("hidden draws at their means", &twin)?;
    if sim.world == latentact::synth::World::V2 {
        // v2: the person's grasp, motion and timing as drawn, no label noise.
        sim.label_noise = false;
        score("at their means, no label noise", &twins(&sim)?)?;
        sim.label_noise = true;
    }
    // The mean of K redrawn twins: the orientations are unwrapped about the
    // first twin's before averaging (the vectors flip across pi).
    let mut mean = vec![0.0f32; truth.len()];
    let mut first: Option<Vec<f32>> = None;
    for j in 0..k {
        sim.hidden = HiddenDraws::Redrawn(j + 1);
        let mut draw = twins(&sim)?;
        if let Some(f) = &first {
            for row in 0..draw.len() / pose {
                let r = row * pose;
                let v = unwrap_near(&draw[r..r + 3], &f[r..r + 3]);
                draw[r..r + 3].copy_from_slice(&v);
            }
        } else {
            first = Some(draw.clone());
        }
        for (m, d) in mean.iter_mut().zip(&draw) {
            *m += d / k as f32;
        }
    }
    score(&format!("mean of {k} redrawn"), &mean)?;
    let mut with_hand = twin.clone();
    for row in 0..with_hand.len() / pose {
        with_hand[row * pose + 3..row * pose + 58]
            .copy_from_slice(&truth[row * pose + 3..row * pose + 58]);
    }
    score("at their means + true fingers, betas", &with_hand)?;
    let mut lookup = latentact::model::lookup::fit(
        &data,
        &data.split(split)?.train,
        parse_method("action-mean")?.lookup_key().expect("a lookup"),
    )?;
    let cond = Conditioning {
        setting: Setting::Forecast,
        variant: Variant::Hand,
        stochastic: false,
    };
    score("action mean", &lookup.predict(&batch, cond)?.trajectory)?;
    Ok(())
}

/// The axis-angle vector of the rotation `v` that lies nearest `near`
/// (`v` or its twin across pi: (|v| - 2 pi) v / |v|).
fn unwrap_near(v: &[f32], near: &[f32]) -> [f32; 3] {
    let v = glam::Vec3::from_slice(v);
    let near = glam::Vec3::from_slice(near);
    let theta = v.length();
    if theta < 1e-6 {
        return v.to_array();
    }
    let other = v * ((theta - std::f32::consts::TAU) / theta);
    if other.distance(near) < v.distance(near) {
        other.to_array()
    } else {
        v.to_array()
    }
}
