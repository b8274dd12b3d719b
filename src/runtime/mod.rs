//! The runtime: device context, tensors, buffer pool and kernel dispatch.

pub mod context;
pub mod error;
pub mod pool;
pub mod tensor;
pub mod wgsl;

pub use context::{grid_1d, AdapterKind, Context, KernelSpec};
pub use error::{shape_err, Error, Result};
pub use tensor::{numel, DType, Tensor};
