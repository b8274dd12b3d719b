//! latentact-reference: every latentact op in plain Rust on the CPU.
//!
//! This crate is the oracle the WGSL kernels are tested against. It is written
//! for clarity, not speed, and shares no code with the GPU launchers: loops
//! follow the mathematical definition, accumulating in f64 where it matters.
//! Tensors are plain row-major `&[f32]` slices with their shapes passed beside.

pub mod adamw;
pub mod attention;
pub mod attention_backward;
pub mod conv3d;
pub mod conv3d_backward;
pub mod diffusion;
pub mod elementwise;
pub mod gumbel;
pub mod layernorm;
pub mod layernorm_backward;
pub mod lbs;
pub mod lbs_backward;
pub mod loss;
pub mod matmul;
pub mod matmul_backward;
pub mod maxpool3d;
pub mod maxpool3d_backward;
pub mod metrics;
pub mod reduce;
pub mod reduce_backward;
pub mod shape;
pub mod shape_backward;
pub mod softmax;
pub mod softmax_backward;
pub mod vq;
pub mod vq_ema;
