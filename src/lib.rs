//! latentact: LatentAct (CVPR 2025) on a small ML runtime of its own —
//! hand-written WGSL compute kernels on wgpu, checked against the CPU
//! reference crate `latentact-reference`.

pub mod autograd;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod data;
pub mod fuzzing;
pub mod lock;
pub mod metrics;
pub mod model;
pub mod nn;
pub mod ops;
pub mod optim;
pub mod progress;
pub mod render;
pub mod runtime;
pub mod synth;
pub mod tensor_io;
pub mod train;

pub use runtime::{Context, ContextOptions, DType, Error, Result, Tensor};
/// The wgpu this crate is built on, so a host's device and ours agree on the version.
pub use wgpu;
pub mod eval;
pub mod mano;
pub mod pipeline;
