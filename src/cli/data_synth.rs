//! `latentact data synth` (the synthetic world as a dataset) and
//! `latentact data inspect` (counts per split, action and object; PNG
//! strips of clips with their contact maps).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use clap::Args;
use glam::{Mat4, Vec3};

use crate::data::{Dataset, SplitKind};
use crate::mano::load_or_procedural;
use crate::model::trajectory;
use crate::ops::lbs::{NUM_BETAS, NUM_VERTS, POSE_DIM};
use crate::render::{contact_colors, strip, Camera, Intrinsics, Mesh, Rasterizer, RenderOptions};
use crate::runtime::{Context, Tensor};
use crate::synth::{synthesize, SynthConfig, World};

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Number of clips, 1..=1000000 (and the dataset at most 32 GiB).
    #[arg(long, default_value_t = 2000, value_parser = super::limits::clips)]
    clips: usize,
    /// Output dataset directory (must not exist unless --force).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seed: clip i depends on (seed, i) only; the splits use it too.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames per clip (T), 1..=1000.
    #[arg(long, default_value_t = 30, value_parser = super::limits::frames)]
    frames: usize,
    /// A MANO asset; default: the bundled procedural hand.
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
    /// Clips per shard file, 1..=65536 (and a shard at most 2 GiB).
    #[arg(long, default_value_t = 256, value_parser = super::limits::shard_size)]
    shard_size: usize,
    /// Replace an existing dataset at --out.
    #[arg(long)]
    force: bool,
    /// Which synthetic world: v2 (several grasps and motions per action, phases with per-clip
    /// timing, estimator-like label noise; docs/synthetic-world.md) or v1 (one grasp and one
    /// motion per action, the world of datasets made before v2).
    #[arg(long, default_value = "v2", value_parser = parse_world)]
    world: World,
    /// Also store every frame's own hand-visible image features (`frame_features` [N, T, 768]),
    /// which the official InterCode decoder reads in training (`train --intercode-images
    /// per-frame`, `benchmark`'s default). About 1.5× the synthesis time and 2× the disk.
    #[arg(long)]
    frame_features: bool,
}

fn parse_world(s: &str) -> Result<World, String> {
    World::parse(s).map_err(|e| e.to_string())
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The dataset directory.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Render this many clips (the first of each of several tasks) as PNG strips.
    #[arg(long, default_value_t = 0)]
    render: usize,
    /// Where the PNGs go (default: DIR/inspect).
    #[arg(long, value_name = "DIR")]
    png_out: Option<PathBuf>,
}

pub fn synth(args: &SynthArgs) -> anyhow::Result<()> {
    use super::limits::{dataset_bytes, gib, MAX_DATASET_BYTES, MAX_SHARD_BYTES};
    let need = dataset_bytes(args.clips, args.frames, args.frame_features);
    if need > MAX_DATASET_BYTES {
        anyhow::bail!(
            "--clips {} × --frames {} needs about {} (a dataset is read into memory whole); \
             the limit is {}: use fewer clips or frames",
            args.clips,
            args.frames,
            gib(need),
            gib(MAX_DATASET_BYTES)
        );
    }
    let shard = dataset_bytes(
        args.shard_size.min(args.clips),
        args.frames,
        args.frame_features,
    );
    if shard > MAX_SHARD_BYTES {
        anyhow::bail!(
            "--shard-size {} × --frames {} makes shards of about {}; the limit is {}: \
             use a smaller --shard-size",
            args.shard_size,
            args.frames,
            gib(shard),
            gib(MAX_SHARD_BYTES)
        );
    }
    let asset = load_or_procedural(args.mano.as_deref())?;
    let ctx = Context::new()?;
    let config = SynthConfig {
        clips: args.clips,
        frames: args.frames,
        seed: args.seed,
        shard_size: args.shard_size,
        replace: args.force,
        world: args.world,
        frame_features: args.frame_features,
    };
    let bar = crate::progress::bar(args.clips as u64, "synth", "clips");
    let start = Instant::now();
    let (manifest, stats) = synthesize(&ctx, &asset, &config, &args.out, &mut |done| {
        bar.set_position(done as u64)
    })?;
    bar.finish();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "wrote {} clips of {} frames to {} in {secs:.1} s ({:.1} clips/s, world {}, {})",
        manifest.num_clips,
        manifest.frames,
        args.out.display(),
        manifest.num_clips as f64 / secs,
        args.world,
        ctx.adapter_name()
    );
    println!(
        "first frame in contact: {:.1}% of clips; frames with contact: {:.1}%; {:.0} contact \
         vertices per contact frame; hand visible in the first image: {:.1}%",
        100.0 * stats.first_frame_contact_fraction(),
        100.0 * stats.contact_frames as f64 / stats.frames.max(1) as f64,
        stats.mean_contact_vertices(),
        100.0 * stats.hand_visible as f64 / stats.clips.max(1) as f64
    );
    let ds = Dataset::open(&args.out)?;
    print_splits(&ds)?;
    Ok(())
}

fn print_splits(ds: &Dataset) -> anyhow::Result<()> {
    println!("{:<8} {:>7} {:>7} {:>7}", "split", "train", "val", "test");
    for kind in SplitKind::ALL {
        match ds.split(kind) {
            Ok(s) => println!(
                "{:<8} {:>7} {:>7} {:>7}",
                kind.name(),
                s.train.len(),
                s.val.len(),
                s.test.len()
            ),
            Err(_) => println!("{:<8} (none: one value only)", kind.name()),
        }
    }
    Ok(())
}

/// Prints `counts` (name → clips) as a compact table, `columns` per line.
fn print_counts(title: &str, counts: &BTreeMap<String, usize>, columns: usize) {
    println!("{title} ({} with clips):", counts.len());
    let width = counts.keys().map(|k| k.len()).max().unwrap_or(0).min(24);
    let cells: Vec<String> = counts
        .iter()
        .map(|(k, n)| format!("{:<width$} {:>5}", truncate(k, width), n))
        .collect();
    for line in cells.chunks(columns) {
        println!("  {}", line.join("   "));
    }
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

pub fn inspect(args: &InspectArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&args.dir)?;
    let m = &ds.manifest;
    println!(
        "{}: {} clips of {} frames, {} actions, {} objects, {} tasks, {} scenes",
        args.dir.display(),
        ds.len(),
        ds.frames(),
        m.taxonomy.actions.len(),
        m.taxonomy.objects.len(),
        m.taxonomy.tasks.len(),
        m.taxonomy.scenes.len()
    );
    if m.metadata.get("generator").map(String::as_str) == Some("latentact synthetic world") {
        // Synthetic datasets made before world v2 record no world: they are v1.
        let world = m.metadata.get("world").map_or("v1", String::as_str);
        println!("synthetic world {world}");
    }
    println!(
        "per-frame image features: {}",
        if m.frame_features {
            "yes (benchmark's default InterCode input)"
        } else {
            "no (`data synth --frame-features` writes them; benchmark then needs \
             --intercode-images first)"
        }
    );
    print_splits(&ds)?;
    let tax = &m.taxonomy;
    let mut actions = BTreeMap::new();
    let mut objects = BTreeMap::new();
    let mut scenes = BTreeMap::new();
    let mut tasks = BTreeMap::new();
    for l in ds.labels() {
        *actions
            .entry(tax.actions[l.action as usize].clone())
            .or_insert(0) += 1;
        *objects
            .entry(tax.objects[l.object as usize].clone())
            .or_insert(0) += 1;
        *scenes
            .entry(tax.scenes[l.scene as usize].clone())
            .or_insert(0) += 1;
        *tasks.entry(l.task).or_insert(0usize) += 1;
    }
    let visible = (0..ds.len()).filter(|&i| ds.clip(i).hand_visible).count();
    println!(
        "{} of {} tasks have clips; hand visible in {visible} of {} first images",
        tasks.len(),
        tax.tasks.len(),
        ds.len()
    );
    print_counts("clips per scene", &scenes, 2);
    print_counts("clips per action", &actions, 4);
    print_counts("clips per object", &objects, 4);
    if args.render > 0 {
        let out = args
            .png_out
            .clone()
            .unwrap_or_else(|| args.dir.join("inspect"));
        render_clips(&ds, args.render, &out)?;
    }
    Ok(())
}

/// Writes `clip-K.png` for the first `k` clips: frames 0, T/2 and T−1 seen
/// from the first-frame camera turned towards the hand, contact vertices red.
fn render_clips(ds: &Dataset, k: usize, out: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let ctx = Context::new()?;
    let asset = load_or_procedural(None)?;
    let model = asset.model(&ctx)?;
    let faces: Vec<u32> = asset.faces.iter().flatten().copied().collect();
    let raster = Rasterizer::new(&ctx)?;
    let t_len = ds.frames();
    let dim = ds.dims().pose;
    for i in 0..k.min(ds.len()) {
        let clip = ds.clip(i);
        let frames = [0, t_len / 2, t_len - 1];
        let (mut pose, mut betas, mut trans) = (Vec::new(), Vec::new(), Vec::new());
        for &t in &frames {
            let row = &clip.trajectory[t * dim..(t + 1) * dim];
            pose.extend_from_slice(&row[trajectory::POSE]);
            betas.extend_from_slice(&row[trajectory::BETAS]);
            trans.extend_from_slice(&row[trajectory::HAND_TRANS]);
        }
        let n = frames.len();
        let verts = model
            .forward(
                &Tensor::from_slice(&ctx, &pose, &[n, POSE_DIM])?,
                &Tensor::from_slice(&ctx, &betas, &[n, NUM_BETAS])?,
                &Tensor::from_slice(&ctx, &trans, &[n, 3])?,
            )?
            .vertices
            .to_vec()?;
        // Look from the first-frame camera centre at the clip's hand.
        let centre = verts.chunks(3).map(Vec3::from_slice).sum::<Vec3>() / (verts.len() / 3) as f32;
        let camera = Camera::look_at(
            Intrinsics::centred(320.0, 192, 192),
            Vec3::ZERO,
            centre,
            Vec3::NEG_Y,
        )
        .or_else(|_| Camera::new(Intrinsics::centred(160.0, 192, 192), Mat4::IDENTITY))?;
        let mut images = Vec::new();
        for (j, &t) in frames.iter().enumerate() {
            let contact: Vec<bool> = clip.contacts[t * NUM_VERTS..(t + 1) * NUM_VERTS]
                .iter()
                .map(|&c| c != 0)
                .collect();
            let mesh = Mesh::from_flat(&verts[j * NUM_VERTS * 3..(j + 1) * NUM_VERTS * 3], &faces)?
                .with_colors(contact_colors(&contact))?;
            let frame = raster.render(&camera, &[&mesh], &RenderOptions::default())?;
            images.push(frame.rgb_image().expect("shaded render"));
        }
        let refs: Vec<_> = images.iter().collect();
        let path = out.join(format!("clip-{i:04}.png"));
        strip(&refs, 4, [255, 255, 255])?.write_png(&path)?;
        let l = clip.labels;
        println!(
            "rendered clip {i} ({}, {}) to {}",
            ds.manifest.taxonomy.task_name(l.task),
            ds.manifest.taxonomy.scenes[l.scene as usize],
            path.display()
        );
    }
    Ok(())
}
