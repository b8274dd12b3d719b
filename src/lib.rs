//! latentact: LatentAct (CVPR 2025) on a small ML runtime of its own —
//! hand-written WGSL compute kernels on wgpu, checked against the CPU
//! reference crate `latentact-reference`.
//!
//! The layers, from the bottom: [`runtime`] (a device [`Context`] and its
//! [`Tensor`]s; `Context::from_device` for a host that owns its wgpu device),
//! [`ops`] (one launcher per kernel family), [`autograd`] (a tape over the
//! ops), [`nn`] and [`optim`] (PyTorch-named layers and AdamW), then the MANO
//! hand, the data, the models, training and evaluation.
//!
//! Cargo features pick how much of that is built. Without features the core
//! (runtime, ops, autograd, nn, optim, the MANO hand's skinning) depends only
//! on wgpu, bytemuck, pollster, glam, safetensors and half; `models` adds the
//! models, checkpoints, tensor files, data, rendering and metrics; `cli`, the
//! default, adds the command line, synthesis, training and evaluation.
//!
//! A product on the device, and its gradient through the tape:
//!
//! ```
//! use latentact::autograd::{matmul::mm_var, reduce::sum_all, Tape};
//! use latentact::ops::matmul::mm;
//! use latentact::{Context, Tensor};
//!
//! let ctx = Context::new()?;
//! let a = Tensor::from_slice(&ctx, &[1.0, 2.0, 3.0, 4.0], &[2, 2])?;
//! let identity = Tensor::from_slice(&ctx, &[1.0, 0.0, 0.0, 1.0], &[2, 2])?;
//! assert_eq!(mm(&a, &identity)?.to_vec()?, [1.0, 2.0, 3.0, 4.0]);
//!
//! let tape = Tape::new();
//! let x = tape.leaf(a);
//! let total = sum_all(&mm_var(&x, &tape.constant(identity))?)?;
//! let grads = tape.backward(&total)?;
//! // d/dx of the sum of x·I is 1 everywhere.
//! assert_eq!(grads.get(&x).unwrap().to_vec()?, [1.0; 4]);
//! # Ok::<(), latentact::Error>(())
//! ```

// The core: the runtime, the ops, autograd, nn, optim and the MANO hand
// (skinning, the procedural hand). Its only dependencies are wgpu, bytemuck,
// pollster, glam, safetensors and half.
pub mod autograd;
pub mod choice;
pub mod diffusion;
pub mod kernels;
pub mod mano;
pub mod nn;
pub mod op_table;
pub mod ops;
pub mod optim;
pub mod runtime;

// `models`: the models, checkpoints and tensor files, the data and what it
// renders, and the metrics (adds anyhow, serde, serde_json).
#[cfg(feature = "models")]
pub mod checkpoint;
#[cfg(feature = "models")]
pub mod data;
#[cfg(feature = "models")]
pub mod metrics;
#[cfg(feature = "models")]
pub mod model;
#[cfg(feature = "models")]
pub mod render;
#[cfg(feature = "models")]
pub mod tensor_io;

// `cli` (the default): the command line and everything only it and the
// benches use: synthesis, training, evaluation, the pipelines (adds clap,
// indicatif, png).
#[cfg(feature = "cli")]
pub mod bench;
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "cli")]
pub mod eval;
#[cfg(feature = "cli")]
pub mod fuzzing;
#[cfg(feature = "cli")]
pub mod lock;
#[cfg(feature = "cli")]
pub mod pipeline;
#[cfg(feature = "cli")]
pub mod progress;
#[cfg(feature = "cli")]
pub mod synth;
#[cfg(feature = "cli")]
pub mod train;

pub use runtime::{Context, ContextOptions, DType, Error, Result, Tensor};
/// The wgpu this crate is built on, so a host's device and ours agree on the version.
pub use wgpu;
