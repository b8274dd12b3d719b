//! Command-line interface: argument definitions and dispatch to subcommands.

mod bench;
mod data;
mod data_synth;
mod demo;
mod eval;
mod info;
mod kernel;
pub mod limits;
mod mano;
mod predict;
mod render;
mod train;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "latentact",
    version,
    about = "LatentAct hand-motion and contact prediction on a small WGSL/wgpu ML runtime",
    long_about = "LatentAct (CVPR 2025): predict 3D hand motion and per-vertex contact maps from one image, \
an action text and a 3D contact point. Runs on any Vulkan device, including Mesa lavapipe on a CPU.\n\n\
Set LATENTACT_ADAPTER to a substring of an adapter name to pick one (see `latentact info`)."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Show the adapter in use, its driver, features and limits.
    Info(info::InfoArgs),
    /// Run single kernels on named tensors from safetensors files.
    #[command(subcommand)]
    Kernel(kernel::KernelCommand),
    /// Time every kernel family (GFLOP/s where it applies).
    Bench(bench::BenchArgs),
    /// MANO hand assets: export the procedural hand, check an asset, skin parameters.
    #[command(subcommand)]
    Mano(mano::ManoCommand),
    /// Dataset tools: label clips with the data engine (per-vertex contacts, contact points).
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Train one model (intercode, indexer, interpred, hctformer, hctdiff, latentact-diff) on a split.
    Train(train::TrainArgs),
    /// Evaluate trained methods: MPJPE, PA-MPJPE (cm) and contact F1 into metrics.json.
    Eval(eval::EvalArgs),
    /// Predict one interaction trajectory: MANO parameters, contact maps, meshes, picture.
    Predict(predict::PredictArgs),
    /// Figure-6-style picture of a prediction and/or a dataset clip's ground truth.
    Render(render::RenderArgs),
    /// The whole pipeline on the synthetic world with a report (--quick: ≤ 5 minutes).
    Demo(demo::DemoArgs),
    /// The full Table-1 grid over the generalisation splits (resumable): val and test tables
    /// with the diagnostic rows, LatentAct against HCTFormer clip by clip with bootstrap
    /// intervals, and the Indexer per quantizer.
    Benchmark(demo::BenchmarkArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Info(args) => info::run(args),
        Command::Kernel(cmd) => kernel::run(cmd),
        Command::Bench(args) => bench::run(args),
        Command::Mano(cmd) => mano::run(cmd),
        Command::Data(cmd) => data::run(cmd),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Predict(args) => predict::run(args),
        Command::Render(args) => render::run(args),
        Command::Demo(args) => demo::run_demo_cmd(args),
        Command::Benchmark(args) => demo::run_benchmark_cmd(args),
    }
}
