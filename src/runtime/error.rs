//! Errors of the runtime. Every GPU failure is turned into one of these, naming
//! the op and the shapes involved, instead of wgpu's default panic.

use std::fmt;

/// A runtime failure, naming the op and the shapes involved.
#[derive(Debug)]
pub enum Error {
    /// No Vulkan (or Metal) adapter is available.
    NoAdapter {
        /// wgpu's reason, in parentheses, or empty.
        detail: String,
    },

    /// No adapter's name contains the requested substring.
    AdapterNotFound {
        /// The requested substring.
        wanted: String,
        /// The adapters there are.
        available: String,
    },

    /// The adapter refused the device request.
    RequestDevice(String),

    /// A host's device is below `REQUIRED_LIMITS`; the message names each limit.
    DeviceLimits(String),

    /// An op needed a submit or a readback inside `Context::record_into`.
    Recording {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A host's buffer lacks a usage flag or the size an op needs.
    Buffer {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// Operand shapes or dtypes that do not fit the op.
    Shape {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A validation or device error that wgpu reported.
    Gpu {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// The device ran out of memory.
    OutOfMemory {
        /// The op that failed.
        op: String,
        /// What went wrong.
        msg: String,
    },

    /// A kernel includes a shared WGSL module that does not exist.
    MissingInclude {
        /// The kernel's pipeline key.
        kernel: String,
        /// The module it names.
        module: String,
        /// The modules there are.
        known: String,
    },

    /// Mapping a buffer for readback failed.
    Readback(String),

    /// A kernel-variant override names an unknown family or variant, or one
    /// the adapter cannot run; the message names the known ones.
    Variant(String),

    /// A setting (an environment variable or option) has a value it does not
    /// take; the message names the setting and the values it takes.
    Setting(String),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NoAdapter { detail } => write!(
                f,
                "no Vulkan adapter found{detail}. On Debian/Ubuntu install a driver with \
                 `apt-get install mesa-vulkan-drivers` (Mesa lavapipe runs on any CPU)"
            ),
            Error::AdapterNotFound { wanted, available } => write!(
                f,
                "no adapter matches {wanted:?} (ContextOptions::adapter, LATENTACT_ADAPTER); \
                 available: {available}"
            ),
            Error::RequestDevice(msg) => write!(f, "requesting the device failed: {msg}"),
            Error::DeviceLimits(msg) => write!(
                f,
                "the device's limits are below what latentact's kernels need: {msg} \
                 (request at least latentact::runtime::REQUIRED_LIMITS)"
            ),
            Error::Recording { op, msg } | Error::Buffer { op, msg } | Error::Shape { op, msg } => {
                write!(f, "{op}: {msg}")
            }
            Error::Gpu { op, msg } => write!(f, "{op}: GPU error: {msg}"),
            Error::OutOfMemory { op, msg } => write!(f, "{op}: out of GPU memory ({msg})"),
            Error::MissingInclude {
                kernel,
                module,
                known,
            } => write!(
                f,
                "kernel {kernel}: `//! include {module}` names no shared WGSL module (known: {known})"
            ),
            Error::Readback(msg) => write!(f, "readback failed: {msg}"),
            Error::Variant(msg) => write!(f, "kernel variant: {msg}"),
            Error::Setting(msg) => write!(f, "invalid setting: {msg}"),
        }
    }
}

impl std::error::Error for Error {}

/// The runtime's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a shape/argument error raised by an op launcher.
pub fn shape_err(op: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Shape {
        op: op.into(),
        msg: msg.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::Error;

    fn s(op: &str, msg: &str) -> (String, String) {
        (op.to_string(), msg.to_string())
    }

    /// The messages are part of the interface (hosts and tests match them):
    /// these were produced by the former `thiserror` attributes.
    #[test]
    fn messages_are_unchanged() {
        let (op, msg) = s("o", "m");
        let cases = [
            (
                Error::NoAdapter {
                    detail: " (why)".into(),
                },
                "no Vulkan adapter found (why). On Debian/Ubuntu install a driver with \
                 `apt-get install mesa-vulkan-drivers` (Mesa lavapipe runs on any CPU)",
            ),
            (
                Error::AdapterNotFound {
                    wanted: "ll\"vm".into(),
                    available: "a, b".into(),
                },
                "no adapter matches \"ll\\\"vm\" (ContextOptions::adapter, LATENTACT_ADAPTER); \
                 available: a, b",
            ),
            (
                Error::RequestDevice("x".into()),
                "requesting the device failed: x",
            ),
            (
                Error::DeviceLimits("x".into()),
                "the device's limits are below what latentact's kernels need: x \
                 (request at least latentact::runtime::REQUIRED_LIMITS)",
            ),
            (
                Error::Recording {
                    op: op.clone(),
                    msg: msg.clone(),
                },
                "o: m",
            ),
            (
                Error::Buffer {
                    op: op.clone(),
                    msg: msg.clone(),
                },
                "o: m",
            ),
            (
                Error::Shape {
                    op: op.clone(),
                    msg: msg.clone(),
                },
                "o: m",
            ),
            (
                Error::Gpu {
                    op: op.clone(),
                    msg: msg.clone(),
                },
                "o: GPU error: m",
            ),
            (Error::OutOfMemory { op, msg }, "o: out of GPU memory (m)"),
            (
                Error::MissingInclude {
                    kernel: "k".into(),
                    module: "m".into(),
                    known: "a, b".into(),
                },
                "kernel k: `//! include m` names no shared WGSL module (known: a, b)",
            ),
            (Error::Readback("x".into()), "readback failed: x"),
            (Error::Variant("x".into()), "kernel variant: x"),
            (Error::Setting("x".into()), "invalid setting: x"),
        ];
        for (err, want) in cases {
            assert_eq!(err.to_string(), want);
            assert!(std::error::Error::source(&err).is_none());
        }
    }
}
