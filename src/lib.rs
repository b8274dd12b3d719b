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
