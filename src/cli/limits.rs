//! The documented ranges of the size and number flags, as clap value
//! parsers: a value outside its range is refused before anything is
//! allocated, with an error naming the flag (clap adds it) and the range.

use std::ops::RangeInclusive;

/// `s` as an integer in `range`.
fn int_in<T>(s: &str, range: RangeInclusive<T>) -> Result<T, String>
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy,
{
    let v: T = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    if !range.contains(&v) {
        return Err(format!(
            "{v} is out of range: must be in {}..={}",
            range.start(),
            range.end()
        ));
    }
    Ok(v)
}

/// `s` as a finite number in (lo, hi] (`lo` excluded).
fn float_in(s: &str, lo: f64, hi: f64, what: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !v.is_finite() || v <= lo || v > hi {
        let hi = if hi >= 1e6 {
            format!("{hi:e}")
        } else {
            hi.to_string()
        };
        return Err(format!(
            "{} is out of range: {what} must be a finite number in ({lo}, {hi}]",
            s.trim()
        ));
    }
    Ok(v)
}

/// Clips in a synthesised dataset.
pub const MAX_CLIPS: usize = 1_000_000;
/// Frames per clip (the paper uses 30).
pub const MAX_FRAMES: usize = 1_000;
/// Clips per shard file.
pub const MAX_SHARD_SIZE: usize = 65_536;
/// Training batch size.
pub const MAX_BATCH: usize = 4_096;
/// Epochs of a training run.
pub const MAX_EPOCHS: u64 = 1_000_000;
/// Steps of a training run.
pub const MAX_STEPS: u64 = 1_000_000_000;
/// Seconds of a time budget (about 116 days).
pub const MAX_SECONDS: f64 = 1e7;
/// Pixels per side of a rendered view.
pub const MAX_IMAGE: u32 = 4_096;
/// Learning rate.
pub const MAX_LR: f64 = 10.0;

pub fn clips(s: &str) -> Result<usize, String> {
    int_in(s, 1..=MAX_CLIPS)
}
pub fn frames(s: &str) -> Result<usize, String> {
    int_in(s, 1..=MAX_FRAMES)
}
pub fn shard_size(s: &str) -> Result<usize, String> {
    int_in(s, 1..=MAX_SHARD_SIZE)
}
pub fn batch_size(s: &str) -> Result<usize, String> {
    int_in(s, 1..=MAX_BATCH)
}
pub fn epochs(s: &str) -> Result<u64, String> {
    int_in(s, 1..=MAX_EPOCHS)
}
pub fn steps(s: &str) -> Result<u64, String> {
    int_in(s, 1..=MAX_STEPS)
}
pub fn image_size(s: &str) -> Result<u32, String> {
    int_in(s, 16..=MAX_IMAGE)
}
/// Seconds, finite and positive (a time budget, a benchmark duration).
pub fn seconds(s: &str) -> Result<f64, String> {
    float_in(s, 0.0, MAX_SECONDS, "seconds")
}
pub fn weight_decay(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !v.is_finite() || !(0.0..=10.0).contains(&v) {
        return Err(format!("{v} is outside [0, 10]"));
    }
    Ok(v)
}
/// A learning-rate decay factor, in (0, 1].
pub fn lr_gamma(s: &str) -> Result<f64, String> {
    float_in(s, 0.0, 1.0, "--lr-gamma")
}

pub fn learning_rate(s: &str) -> Result<f64, String> {
    float_in(s, 0.0, MAX_LR, "the learning rate")
}

/// Bytes a dataset of `clips` clips of `frames` frames takes on disk and in
/// memory (`Dataset::open` holds every clip): the per-frame trajectory,
/// contacts and contact point, and the per-clip image and text features.
pub fn dataset_bytes(clips: usize, frames: usize, frame_features: bool) -> u128 {
    let d = crate::data::FeatureDims::default();
    let per_frame = 4 * d.pose + d.vertices + 4 * 3 + if frame_features { 4 * d.image } else { 0 };
    let per_clip = frames * per_frame + 4 * (4 * d.image + d.text) + 64;
    clips as u128 * per_clip as u128
}

/// The largest dataset `data synth` writes: `Dataset::open` reads a
/// dataset into memory whole.
pub const MAX_DATASET_BYTES: u128 = 32 << 30;
/// The largest shard (one shard is built in memory).
pub const MAX_SHARD_BYTES: u128 = 2 << 30;

pub fn gib(b: u128) -> String {
    format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64)
}

/// Object-mask dilation radius of the data engine (pixels).
pub fn jitter(s: &str) -> Result<u32, String> {
    int_in(s, 0..=256)
}
/// Depth tolerance of vertex visibility (metres), in [0, 1].
pub fn visibility_eps(s: &str) -> Result<f32, String> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!(
            "{v} is out of range: must be a finite number in [0, 1] (metres)"
        ));
    }
    Ok(v)
}
