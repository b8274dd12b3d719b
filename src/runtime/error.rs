//! Errors of the runtime. Every GPU failure is turned into one of these, naming
//! the op and the shapes involved, instead of wgpu's default panic.

use thiserror::Error;

/// A runtime failure, naming the op and the shapes involved.
#[derive(Debug, Error)]
pub enum Error {
    /// No Vulkan (or Metal) adapter is available.
    #[error(
        "no Vulkan adapter found{detail}. On Debian/Ubuntu install a driver with \
         `apt-get install mesa-vulkan-drivers` (Mesa lavapipe runs on any CPU)"
    )]
    NoAdapter {
        /// wgpu's reason, in parentheses, or empty.
        detail: String,
    },

    /// No adapter's name contains the requested substring.
    #[error(
        "no adapter matches {wanted:?} (ContextOptions::adapter, LATENTACT_ADAPTER); \
         available: {available}"
    )]
    AdapterNotFound {
        /// The requested substring.
        wanted: String,
        /// The adapters there are.
        available: String,
    },

    /// The adapter refused the device request.
    #[error("requesting the device failed: {0}")]
    RequestDevice(String),

    /// A host's device is below `REQUIRED_LIMITS`; the message names each limit.
    #[error(
        "the device's limits are below what latentact's kernels need: {0} \
         (request at least latentact::runtime::REQUIRED_LIMITS)"
    )]
    DeviceLimits(String),

    /// An op needed a submit or a readback inside `Context::record_into`.
    #[error("{op}: {msg}")]
    Recording {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A host's buffer lacks a usage flag or the size an op needs.
    #[error("{op}: {msg}")]
    Buffer {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// Operand shapes or dtypes that do not fit the op.
    #[error("{op}: {msg}")]
    Shape {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A validation or device error that wgpu reported.
    #[error("{op}: GPU error: {msg}")]
    Gpu {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// The device ran out of memory.
    #[error("{op}: out of GPU memory ({msg})")]
    OutOfMemory {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A kernel includes a shared WGSL module that does not exist.
    #[error(
        "kernel {kernel}: `//! include {module}` names no shared WGSL module (known: {known})"
    )]
    MissingInclude {
        /// The kernel's pipeline key.
        kernel: String,
        /// The module it names.
        module: String,
        /// The modules there are.
        known: String,
    },

    /// Mapping a buffer for readback failed.
    #[error("readback failed: {0}")]
    Readback(String),
}

/// The runtime's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a shape/argument error raised by an op launcher.
pub fn shape_err(op: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Shape {
        op: op.into(),
        msg: msg.into(),
    }
}
