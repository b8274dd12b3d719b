#![warn(missing_docs)]
//! Op launchers, one file per kernel family, each beside its WGSL source in
//! `kernels/` and its reference in `reference/src/`.

pub mod attention;
pub mod bench_case;
pub mod conv3d;
pub mod diffusion;
pub mod elementwise;
pub mod gumbel;
pub mod layernorm;
pub mod lbs;
pub mod loss;
pub mod matmul;
pub mod maxpool3d;
pub mod reduce;
pub mod registry;
pub mod shape;
pub mod softmax;
pub mod vq;
pub mod vq_ema;

pub use bench_case::BenchCase;
