//! The launch builder every op records its dispatches with:
//!
//! ```text
//! ctx.launch(&SOFTMAX_ROWS)
//!     .label(&name)
//!     .constants(&[("WG", wg as f64)])
//!     .params(&p)
//!     .bind(&[x.buffer(), out.buffer()])
//!     .grid([rows, 1, 1])?;
//! ```
//!
//! It wraps [`Context::dispatch`]; the kernel's type fixes the parameters'
//! type, and the cache key comes from the kernel and its constants.

use super::context::Context;
use super::error::{Error, Result};
use super::kernel::Kernel;
use super::params::Params;

/// A dispatch being described; [`Launch::grid`] records it.
#[must_use = "a launch records nothing until .grid(..)"]
pub struct Launch<'a, P: Params> {
    ctx: &'a Context,
    kernel: &'a Kernel<P>,
    label: Option<&'a str>,
    constants: &'a [(&'a str, f64)],
    params: Option<&'a P>,
    buffers: &'a [&'a wgpu::Buffer],
}

impl<'a, P: Params> Launch<'a, P> {
    pub(crate) fn new(ctx: &'a Context, kernel: &'a Kernel<P>) -> Self {
        Launch {
            ctx,
            kernel,
            label: None,
            constants: &[],
            params: None,
            buffers: &[],
        }
    }

    /// The op and shapes error messages name (default: the entry point).
    pub fn label(mut self, label: &'a str) -> Self {
        self.label = Some(label);
        self
    }

    /// Pipeline-overridable constants by name (part of the cache key).
    pub fn constants(mut self, constants: &'a [(&'a str, f64)]) -> Self {
        self.constants = constants;
        self
    }

    /// The uniform at binding 0.
    pub fn params(mut self, params: &'a P) -> Self {
        self.params = Some(params);
        self
    }

    /// The storage buffers at bindings 1, 2, ... in order.
    pub fn bind(mut self, buffers: &'a [&'a wgpu::Buffer]) -> Self {
        self.buffers = buffers;
        self
    }

    /// Records the dispatch of `workgroups` into the context's encoder.
    pub fn grid(self, workgroups: [u32; 3]) -> Result<()> {
        let label = self.label.unwrap_or(self.kernel.entry);
        let zeroed;
        let params = match self.params {
            Some(p) => p,
            // Only a kernel without a uniform may leave its parameters out.
            None if size_of::<P>() == 0 => {
                zeroed = <P as bytemuck::Zeroable>::zeroed();
                &zeroed
            }
            None => {
                return Err(Error::Gpu {
                    op: label.into(),
                    msg: format!(
                        "kernel {}:{} takes {} parameters, none given",
                        self.kernel.source.name,
                        self.kernel.entry,
                        P::LAYOUT.rust_name
                    ),
                })
            }
        };
        self.ctx.dispatch(
            label,
            self.kernel,
            self.constants,
            params,
            self.buffers,
            workgroups,
        )
    }
}
