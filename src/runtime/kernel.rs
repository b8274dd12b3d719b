//! Kernel descriptors: a WGSL source, an entry point and the type of its
//! parameters. The pipeline-cache key is derived from the source's name, the
//! entry and the override constants, so no launcher writes one by hand.

use std::fmt::Write;
use std::marker::PhantomData;

use super::params::{Layout, NoParams, Params};

/// A kernel source file: its name under `kernels/` and its text (before
/// include expansion). Made with [`kernel_source!`](crate::kernel_source).
#[derive(Clone, Copy, Debug)]
pub struct Source {
    /// The file name under `kernels/` (`matmul_tiled.wgsl`).
    pub name: &'static str,
    /// The WGSL text, with its `//! include` lines unexpanded.
    pub text: &'static str,
}

/// `Source { name, text }` of a file under `kernels/`, embedded at compile time.
#[macro_export]
#[doc(hidden)]
macro_rules! kernel_source {
    ($file:literal) => {
        $crate::runtime::kernel::Source {
            name: $file,
            text: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/kernels/", $file)),
        }
    };
}

/// One entry point of a source, launched with parameters of type `P`
/// ([`NoParams`] when it binds no uniform). Launch it with
/// [`Context::launch`](super::Context::launch).
pub struct Kernel<P = NoParams> {
    /// The WGSL source.
    pub source: Source,
    /// The entry point's name.
    pub entry: &'static str,
    params: PhantomData<fn(P)>,
}

impl<P: Params> Kernel<P> {
    /// The entry point `entry` of `source`.
    pub const fn new(source: Source, entry: &'static str) -> Self {
        Kernel {
            source,
            entry,
            params: PhantomData,
        }
    }

    /// The kernel without its parameter type, for the registry the layout
    /// test reads.
    pub const fn info(&self) -> KernelInfo {
        KernelInfo {
            source: self.source,
            entry: self.entry,
            params: P::LAYOUT,
        }
    }
}

/// The vec4 variant of a per-element kernel and 4 elements per invocation
/// where every one of `lengths` is a multiple of 4, else the scalar variant
/// and 1. On llvmpipe a vec4 storage access costs about what a scalar one
/// does (docs/performance.md, change 6).
pub fn vec4_or<'k, P>(
    lengths: &[usize],
    vec4: &'k Kernel<P>,
    scalar: &'k Kernel<P>,
) -> (&'k Kernel<P>, usize) {
    if lengths.iter().all(|l| l.is_multiple_of(4)) {
        (vec4, 4)
    } else {
        (scalar, 1)
    }
}

/// The widest of a per-element kernel's variants that `lengths` allow: the
/// 16-element one (mat4x4 accesses) where every length is a multiple of 16,
/// else [`vec4_or`]'s choice, with the elements per invocation. llvmpipe's
/// cost per access is mostly per lane (docs/performance.md, change 11).
pub fn widest<'k, P>(
    lengths: &[usize],
    x16: &'k Kernel<P>,
    vec4: &'k Kernel<P>,
    scalar: &'k Kernel<P>,
) -> (&'k Kernel<P>, usize) {
    if lengths.iter().all(|l| l.is_multiple_of(16)) {
        (x16, 16)
    } else {
        vec4_or(lengths, vec4, scalar)
    }
}

/// A registered kernel: source, entry point and its parameters' layout.
#[derive(Clone, Copy, Debug)]
pub struct KernelInfo {
    /// The WGSL source.
    pub source: Source,
    /// The entry point's name.
    pub entry: &'static str,
    /// Its parameters' layout (size 0: binds no uniform).
    pub params: &'static Layout,
}

/// The pipeline-cache key of `entry` in the source `source` with override
/// `constants`: `source:entry` and then `:NAME=value` per constant, unique
/// per combination by construction.
pub fn pipeline_key(source: &str, entry: &str, constants: &[(&str, f64)]) -> String {
    let mut key = format!("{source}:{entry}");
    for (name, value) in constants {
        let _ = write!(key, ":{name}={value}");
    }
    key
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_differ_by_source_entry_and_constants() {
        let a = pipeline_key("a.wgsl", "main", &[]);
        assert_eq!(a, "a.wgsl:main");
        assert_ne!(a, pipeline_key("b.wgsl", "main", &[]));
        assert_ne!(a, pipeline_key("a.wgsl", "other", &[]));
        assert_eq!(
            pipeline_key("a.wgsl", "main", &[("WG", 64.0), ("T", 0.5)]),
            "a.wgsl:main:WG=64:T=0.5"
        );
        assert_ne!(
            pipeline_key("a.wgsl", "main", &[("WG", 64.0)]),
            pipeline_key("a.wgsl", "main", &[("WG", 128.0)])
        );
    }
}
