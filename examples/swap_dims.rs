//! Diagnostic: which trajectory dimensions a method's PA-MPJPE error comes
//! from. Takes two dumps of `dump_predictions` on the same clips (A: the
//! method, B: another predictor or the truth), replaces A's dimensions of
//! each group by B's, re-skins and prints MPJPE / PA-MPJPE.
//!
//! cargo run --release --example swap_dims -- A.safetensors B.safetensors
//! (groups: orient 0..3, fingers 3..48, betas 48..58, translation 58..61;
//! B = "truth" takes A's own truth.)

use std::path::PathBuf;

use latentact::metrics::pose::PoseMetrics;
use latentact::runtime::Context;
use latentact::tensor_io::{read_safetensors, HostTensor};

fn f32s(t: &HostTensor) -> anyhow::Result<Vec<f32>> {
    match t {
        HostTensor::F32 { data, .. } => Ok(data.clone()),
        _ => anyhow::bail!("expected an f32 tensor"),
    }
}

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 2 {
        anyhow::bail!("usage: swap_dims A.safetensors (B.safetensors | truth)");
    }
    let ta = read_safetensors(&PathBuf::from(&a[0]))?;
    let pred = f32s(&ta["trajectory"])?;
    let truth = f32s(&ta["truth"])?;
    let other = if a[1] == "truth" {
        truth.clone()
    } else {
        f32s(&read_safetensors(&PathBuf::from(&a[1]))?["trajectory"])?
    };
    let ctx = Context::new()?;
    let skinner =
        latentact::eval::HandSkinner::new(&ctx, &latentact::mano::procedural::right_hand())?;
    let t = match &ta["trajectory"] {
        HostTensor::F32 { shape, .. } if shape.len() == 3 => shape[1],
        _ => anyhow::bail!("{}: trajectory is not [N, T, 70] f32", a[0]),
    };
    let gt = skinner.skin(&truth, "truth")?.keypoints;
    // (name, [start, end) ranges of the 70 dims).
    let groups: [(&str, &[(usize, usize)]); 8] = [
        ("none", &[]),
        ("orient", &[(0, 3)]),
        ("fingers", &[(3, 48)]),
        ("betas", &[(48, 58)]),
        ("translation", &[(58, 61)]),
        ("fingers+betas", &[(3, 48), (48, 58)]),
        ("orient+translation", &[(0, 3), (58, 61)]),
        ("all hand", &[(0, 61)]),
    ];
    for (name, ranges) in groups {
        let mut mixed = pred.clone();
        for row in 0..mixed.len() / 70 {
            for &(start, end) in ranges {
                for d in start..end {
                    mixed[row * 70 + d] = other[row * 70 + d];
                }
            }
        }
        let kp = skinner.skin(&mixed, "mixed")?.keypoints;
        let n = kp.len() / (t * 63);
        let mut m = PoseMetrics::new();
        m.add_host(&kp, &gt, &[n, t, 21, 3])?;
        println!(
            "{name:>20}: MPJPE {:.2} PA {:.2}",
            m.mpjpe_cm(),
            m.pa_mpjpe_cm()
        );
    }
    Ok(())
}
