#![warn(missing_docs)]
//! Reverse-mode automatic differentiation: the tape and the differentiable ops.

pub mod tape;

pub use tape::{BackwardFn, Grads, Tape, Var};

pub mod attention;
pub mod conv3d;
pub mod diffusion;
pub mod elementwise;
pub mod layernorm;
pub mod lbs;
pub mod loss;
pub mod matmul;
pub mod reduce;
pub mod registry;
pub mod shape;
pub mod softmax;
pub mod vq;
