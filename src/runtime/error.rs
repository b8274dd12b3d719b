//! Errors of the runtime. Every GPU failure is turned into one of these, naming
//! the op and the shapes involved, instead of wgpu's default panic.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    #[error(
        "no Vulkan adapter found{detail}. On Debian/Ubuntu install a driver with \
         `apt-get install mesa-vulkan-drivers` (Mesa lavapipe runs on any CPU)"
    )]
    NoAdapter { detail: String },

    #[error(
        "no adapter matches {wanted:?} (ContextOptions::adapter, LATENTACT_ADAPTER); \
         available: {available}"
    )]
    AdapterNotFound { wanted: String, available: String },

    #[error("requesting the device failed: {0}")]
    RequestDevice(String),

    #[error(
        "the device's limits are below what latentact's kernels need: {0} \
         (request at least latentact::runtime::REQUIRED_LIMITS)"
    )]
    DeviceLimits(String),

    #[error("{op}: {msg}")]
    Recording { op: String, msg: String },

    #[error("{op}: {msg}")]
    Buffer { op: String, msg: String },

    #[error("{op}: {msg}")]
    Shape { op: String, msg: String },

    #[error("{op}: GPU error: {msg}")]
    Gpu { op: String, msg: String },

    #[error("{op}: out of GPU memory ({msg})")]
    OutOfMemory { op: String, msg: String },

    #[error(
        "kernel {kernel}: `//! include {module}` names no shared WGSL module (known: {known})"
    )]
    MissingInclude {
        kernel: String,
        module: String,
        known: String,
    },

    #[error("readback failed: {0}")]
    Readback(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a shape/argument error raised by an op launcher.
pub fn shape_err(op: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Shape {
        op: op.into(),
        msg: msg.into(),
    }
}
