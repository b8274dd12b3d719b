//! The synthetic interaction world (SPEC §5): the embedded default dataset.
//! HoloAssist and ARCTIC cannot be downloaded here, so clips of a right hand
//! manipulating primitive-shaped objects are simulated with the MANO model,
//! labelled by the data engine from rendered object masks, and described by
//! frozen image and text feature maps. See `docs/synthetic-world.md`.
//!
//! - `taxonomy`: 24 actions (grasp type, closure profile, motion), 120
//!   object categories (shape, size, affordances), ~800 tasks, 2 scenes;
//! - `motion`: the motion primitive of each action over a clip;
//! - `scene`: camera placement, field of view and appearance per scene;
//! - `features`: the frozen image (768) and text (512) feature maps;
//! - `world`: simulating one clip (`WorldSimulator::simulate`);
//! - `v2`: world v2's grasp and motion variants, phases and label noise
//!   (`World` selects v1 or v2).
//!
//! `synthesize` writes a dataset through the atomic `DatasetWriter`.

pub mod features;
pub mod motion;
pub mod scene;
pub mod taxonomy;
pub mod v2;
pub mod world;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use crate::data::{DatasetSpec, DatasetWriter, Manifest};
use crate::mano::ManoAsset;
use crate::runtime::Context;

pub use v2::World;
pub use world::{clip_seed, HiddenDraws, SimulatedClip, WorldSimulator, LABEL_SIZE};

/// What to synthesise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthConfig {
    pub clips: usize,
    /// T, frames per clip (SPEC: 30; tests and the tiny preset: 8).
    pub frames: usize,
    /// Clip i depends on (seed, i) only; the splits use the seed too.
    pub seed: u64,
    pub shard_size: usize,
    /// Replace an existing dataset at the output path.
    pub replace: bool,
    /// Which world (recorded in the manifest metadata as `world`).
    pub world: World,
    /// Store every frame's hand-visible image features (`frame_features`;
    /// the official InterCode decoder's input). About 1.5× the synthesis time.
    pub frame_features: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            clips: 2000,
            frames: 30,
            seed: 0,
            shard_size: 256,
            replace: false,
            world: World::V1,
            frame_features: false,
        }
    }
}

/// Label statistics over the synthesised clips.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SynthStats {
    pub clips: usize,
    /// Clips whose first frame has a contact vertex.
    pub first_frame_contact: usize,
    /// Frames with a contact vertex, over all clips.
    pub contact_frames: usize,
    pub frames: usize,
    /// Contact labels summed over contact frames.
    pub contact_vertices: usize,
    pub hand_visible: usize,
}

impl SynthStats {
    pub fn add(&mut self, clip: &crate::data::Clip, frames: usize) {
        self.clips += 1;
        self.frames += frames;
        self.hand_visible += clip.hand_visible as usize;
        let v = clip.contacts.len() / frames.max(1);
        for t in 0..frames {
            let n = clip.contacts[t * v..(t + 1) * v]
                .iter()
                .filter(|&&c| c != 0)
                .count();
            if n > 0 {
                self.contact_frames += 1;
                self.contact_vertices += n;
                if t == 0 {
                    self.first_frame_contact += 1;
                }
            }
        }
    }

    pub fn first_frame_contact_fraction(&self) -> f64 {
        self.first_frame_contact as f64 / self.clips.max(1) as f64
    }

    /// Mean contact vertices of a frame with contact.
    pub fn mean_contact_vertices(&self) -> f64 {
        self.contact_vertices as f64 / self.contact_frames.max(1) as f64
    }
}

/// Synthesises `config.clips` clips into a dataset at `out` (atomically:
/// nothing appears under `out` unless every clip was written), calling
/// `progress(done)` after each clip.
pub fn synthesize(
    ctx: &Arc<Context>,
    asset: &ManoAsset,
    config: &SynthConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize),
) -> anyhow::Result<(Manifest, SynthStats)> {
    if config.clips == 0 {
        anyhow::bail!("synthesising {}: need at least one clip", out.display());
    }
    let mut sim = WorldSimulator::with_world(ctx, asset, config.frames, config.world)?;
    sim.frame_features = config.frame_features;
    let mut spec = DatasetSpec::new(config.frames, taxonomy::taxonomy());
    spec.frame_features = config.frame_features;
    spec.shard_size = config.shard_size;
    spec.split_seed = config.seed;
    spec.metadata = BTreeMap::from([
        ("generator".into(), "latentact synthetic world".into()),
        ("world".into(), config.world.name().into()),
        ("seed".into(), config.seed.to_string()),
        ("label_size".into(), format!("{LABEL_SIZE}x{LABEL_SIZE}")),
        (
            "image_features".into(),
            "16x16 pooled 64x64 render, fixed random projection + tanh".into(),
        ),
        (
            "text_features".into(),
            "mean of FNV-1a-seeded word vectors, L2-normalised".into(),
        ),
    ]);
    let mut writer = if config.replace {
        DatasetWriter::create_replacing(out, spec)?
    } else {
        DatasetWriter::create(out, spec)?
    };
    let mut stats = SynthStats::default();
    for i in 0..config.clips {
        let sim_clip = sim
            .simulate(config.seed, i as u64)
            .map_err(|e| anyhow::anyhow!("synthesising clip {i} for {}: {e:#}", out.display()))?;
        stats.add(&sim_clip.clip, config.frames);
        writer.add(&sim_clip.clip)?;
        progress(i + 1);
    }
    Ok((writer.finish()?, stats))
}

/// Benchmarks: rasterising a 256² hand mask and simulating one clip of 30
/// frames (its time in ms equals the time of 1 000 clips in seconds).
pub fn bench_cases(ctx: &Arc<Context>) -> crate::Result<Vec<crate::bench::BenchCase>> {
    use crate::render::{Camera, Intrinsics, Mesh, Rasterizer, RenderOptions};
    let asset = crate::mano::procedural::right_hand();
    let mut cases = Vec::new();

    let model = asset.model(ctx)?;
    let mut pose = crate::mano::poses::PINCH.to_vec();
    pose[..3].copy_from_slice(&[2.0, 0.3, -0.4]);
    let out = model.forward(
        &crate::Tensor::from_slice(ctx, &pose, &[1, 48])?,
        &crate::Tensor::zeros(ctx, &[1, 10]),
        &crate::Tensor::from_slice(ctx, &[0.0, 0.0, 0.45], &[1, 3])?,
    )?;
    let faces: Vec<u32> = asset.faces.iter().flatten().copied().collect();
    let hand = Mesh::from_flat(&out.vertices.to_vec()?, &faces)?;
    let camera = Camera::new(Intrinsics::centred(240.0, 256, 256), glam::Mat4::IDENTITY)?;
    let raster = Rasterizer::new(ctx)?;
    cases.push(crate::bench::BenchCase {
        name: "synth/hand_mask".into(),
        shape: vec![256, 256],
        flops: None,
        bytes: None,
        run: Box::new(move || {
            raster
                .render(&camera, &[&hand], &RenderOptions::labels())
                .map(|_| ())
        }),
    });

    for world in World::ALL {
        let sim = WorldSimulator::with_world(ctx, &asset, 30, world)
            .map_err(|e| crate::runtime::shape_err("synth bench", format!("{e:#}")))?;
        let mut index = 0u64;
        let name = match world {
            // The v1 name is the one earlier bench records use.
            World::V1 => "synth/clip (ms = s per 1000 clips)".to_string(),
            w => format!("synth/clip {w} (ms = s per 1000 clips)"),
        };
        cases.push(crate::bench::BenchCase {
            name,
            shape: vec![1, 30],
            flops: None,
            bytes: None,
            run: Box::new(move || {
                index += 1;
                sim.simulate(0, index)
                    .map(|_| ())
                    .map_err(|e| crate::runtime::shape_err("synth bench", format!("{e:#}")))
            }),
        });
    }
    Ok(cases)
}
