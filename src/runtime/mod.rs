#![warn(missing_docs)]
//! The runtime: device context, tensors, buffer pool and kernel dispatch.

pub mod context;
pub mod error;
pub mod frozen;
pub mod host_tensor;
pub mod kernel;
pub mod launch;
pub mod options;
pub mod params;
pub mod pool;
pub mod profiler;
pub(crate) mod scope;
pub mod tensor;
pub mod variant;
pub mod wgsl;

pub use context::{grid_1d, AdapterKind, Context, REQUIRED_LIMITS};
pub use error::{shape_err, Error, Result};
pub use host_tensor::HostTensor;
pub use kernel::{Kernel, KernelInfo, Source};
pub use launch::Launch;
pub use options::{ContextOptions, ErrorHandler};
pub use params::{NoParams, Params};
pub use profiler::{ProfileMode, ProfileRow};
pub use tensor::{numel, DType, Tensor};
pub use variant::{Family, FamilyInfo, KernelVariant, VariantOverrides, VariantsRan};
