//! `latentact demo` and `latentact benchmark`: the whole pipeline.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::choice::Choice;
use crate::model::contact_module::{ContactUnknown, ContactVolume};
use crate::model::Preset;
use crate::ops::vq_ema::DeadCodeReset;
use crate::pipeline::benchmark::{run_benchmark, Ablation, SettingModels};
use crate::pipeline::demo::{run_demo, DemoPlan};
use crate::pipeline::{parse_list, parse_split, StagePlan};
use crate::runtime::Context;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// The ≤ 5-minute plan (fewer clips, shorter stage budgets) instead of the
    /// ≤ 15-minute one (on 2-core lavapipe: the default took 14 min 39 s).
    #[arg(long)]
    quick: bool,
    /// Report folder: report.md, metrics.json, table.md, <model>/loss.png, renders/.
    #[arg(long, value_name = "DIR", default_value = "demo-out")]
    out: PathBuf,
    /// Seed of the synthetic world, the initialisation and the training noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Use this dataset instead of synthesising one into OUT/data.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// MANO asset (default: the bundled procedural hand).
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
    /// Train every stage without one loss, at the demo's budgets: `no-contact` (the
    /// paper's Table 5: the contact-map loss weight 0). Give another --out to keep the
    /// full run.
    #[arg(long, value_name = "ABLATION", value_parser = parse_ablation)]
    ablation: Option<Ablation>,
    /// Leave out HCTDiff and LatentAct-Diff: the regressors' four stages alone, without the
    /// diffusion stages' 210 s of training and their sampling.
    #[arg(long)]
    no_diffusion: bool,
}

pub fn run_demo_cmd(args: DemoArgs) -> anyhow::Result<()> {
    let mut plan = DemoPlan {
        ablation: args.ablation,
        ..if args.quick {
            DemoPlan::quick()
        } else {
            DemoPlan::default_plan()
        }
    };
    if args.no_diffusion {
        plan.without_diffusion();
    }
    let ctx = Context::new()?;
    let report = run_demo(
        &ctx,
        &plan,
        args.data.as_deref(),
        &args.out,
        args.seed,
        args.mano.as_deref(),
    )?;
    println!("report: {}", report.display());
    Ok(())
}

#[derive(Args, Debug)]
pub struct BenchmarkArgs {
    /// Dataset directory.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Splits, comma-separated: task, object, action, scene.
    #[arg(long, default_value = "task,object,action,scene")]
    splits: String,
    /// Model preset.
    #[arg(long, default_value = "small")]
    preset: String,
    /// Epochs per stage at most, 1..=1000000 (50: the official code's).
    #[arg(long, default_value_t = 50, value_parser = super::limits::epochs)]
    epochs: u64,
    /// Early stopping, the same rule for every stage: a stage ends once this many
    /// validations in a row (one per epoch) have not improved on its best, 1..=1000000.
    /// (10: at 600 clips, 5 stopped InterCode at epoch 14 on val noise, while it kept
    /// improving to the 50-epoch cap; docs/model-diagnosis.md item 34.)
    #[arg(long, default_value_t = 10, value_parser = super::limits::epochs)]
    patience: u64,
    /// Step limit per stage, 1..=1e9 (default: none).
    #[arg(long, value_parser = super::limits::steps)]
    steps: Option<u64>,
    /// Wall-clock budget per stage in seconds, a finite number in (0, 1e7] (default: none).
    #[arg(long, value_name = "SECONDS", value_parser = super::limits::seconds)]
    time_budget: Option<f64>,
    /// Seed of every stage's initialisation and training noise (data order, dropout, Gumbel draws).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder: <split>/<model>/, <split>/metrics.json, report.md. A rerun into it
    /// skips the stages that finished (finished.json, or a history that shows a rule ended
    /// them), resumes a stage that was cut off, and evaluates only the rows metrics.json
    /// lacks (a row without per-clip figures, from an older run, counts as lacking).
    #[arg(long, value_name = "DIR", default_value = "benchmark-out")]
    out: PathBuf,
    /// MANO asset (default: the bundled procedural hand).
    #[arg(long, value_name = "MANO.safetensors")]
    mano: Option<PathBuf>,
    /// Train every stage without one loss, into OUT/<ablation>/: `no-contact` (the paper's
    /// Table 5: the contact-map loss weight 0).
    #[arg(long, value_name = "ABLATION", value_parser = parse_ablation)]
    ablation: Option<Ablation>,
    /// DDIM steps of HCTDiff's and LatentAct-Diff's sampling, 1..=1000.
    #[arg(long, default_value_t = crate::model::preset::DEFAULT_SAMPLING_STEPS as u32, value_name = "N",
          value_parser = clap::value_parser!(u32).range(1..=crate::diffusion::STEPS as i64))]
    sampling_steps: u32,
    /// Which batch rows InterCode's dead codes are reset to: `official` (the first K rows,
    /// the official `_tile(x)[:K]`) or `random` (ours, the demo's and `train`'s default).
    #[arg(long, default_value = "official", value_parser = DeadCodeReset::parse)]
    dead_code_reset: DeadCodeReset,
    /// What the contact module takes for a clip without a contact point: `volume` (the
    /// official learned 16³ input volume in place of the heatmap) or `features` (ours, a
    /// learned 32-vector in place of the module's output; the demo's and `train`'s default).
    #[arg(long, default_value = "volume", value_parser = ContactUnknown::parse)]
    contact_unknown: ContactUnknown,
    /// `per-setting` (the official code: every stage after InterCode trained once per setting,
    /// forecast/interp × hand/nohand, into OUT/<split>/<setting>/, each setting scored with
    /// its own models; about four times the training) or `shared` (ours and the demo's: one
    /// model per method for all four settings).
    #[arg(long, default_value = "per-setting", value_parser = SettingModels::parse)]
    models: SettingModels,
    /// The contact module's heatmap: `vertices` (the official volume, a Gaussian at every contact
    /// vertex of the frame) or `centroid` (ours and the demo's: one at the contact point).
    #[arg(long, default_value = "vertices", value_parser = ContactVolume::parse)]
    contact_volume: ContactVolume,
    /// The image features InterCode's decoder reads while InterCode trains: `per-frame` (the
    /// official decoder: each frame's own; the data must come from `data synth
    /// --frame-features`) or `first` (ours and the demo's: the first frame's).
    #[arg(long, default_value = "per-frame", value_parser = crate::model::inputs::InterCodeImages::parse)]
    intercode_images: crate::model::inputs::InterCodeImages,
    /// Where the Indexer, InterPred and LatentAct-Diff take the interpolation setting's goal
    /// image: `sum` (the official data loader: the first and goal features summed into one
    /// input) or `slot` (ours and the demo's: an input of its own).
    #[arg(long, default_value = "sum", value_parser = crate::model::inputs::GoalInput::parse)]
    goal_input: crate::model::inputs::GoalInput,
    /// Leave out HCTDiff and LatentAct-Diff (their training and rows). A later run without
    /// the flag into the same --out trains them and adds their rows to the existing metrics.
    #[arg(long)]
    no_diffusion: bool,
}

fn parse_ablation(s: &str) -> Result<Ablation, String> {
    Ablation::parse(s).map_err(|e| e.to_string())
}

pub fn run_benchmark_cmd(args: BenchmarkArgs) -> anyhow::Result<()> {
    let splits =
        parse_list(&args.splits, parse_split).map_err(|e| anyhow::anyhow!("--splits: {e:#}"))?;
    let preset = Preset {
        sampling_steps: args.sampling_steps as usize,
        dead_code_reset: args.dead_code_reset,
        contact_unknown: args.contact_unknown,
        contact_volume: args.contact_volume,
        intercode_images: args.intercode_images,
        goal_input: args.goal_input,
        ..Preset::by_name(&args.preset)?
    };
    let plan = StagePlan {
        epochs: args.epochs,
        max_steps: args.steps,
        time_budget: args.time_budget.map(Duration::from_secs_f64),
        patience: Some(args.patience),
    };
    let ctx = Context::new()?;
    let report = run_benchmark(
        &ctx,
        &args.data,
        &splits,
        &preset,
        &plan,
        args.seed,
        args.mano.as_deref(),
        args.ablation,
        args.models,
        !args.no_diffusion,
        &args.out,
    )?;
    println!("report: {}", report.display());
    Ok(())
}
