//! What a [`Context`](super::Context) is built with. Library code never reads
//! the environment: `ContextOptions::from_env()` is the one place that maps the
//! `LATENTACT_*` (and wgpu's `WGPU_*`) variables onto options, for the CLI,
//! the tests and the benches.

use std::fmt;
use std::sync::Arc;

use super::context::AdapterKind;
use super::error::{Error, Result};
use super::profiler::ProfileMode;
use super::variant::VariantOverrides;

/// A caller's handler for device errors that escape every error scope; see
/// [`ContextOptions::on_uncaptured_error`].
pub type ErrorHandler = Arc<dyn Fn(&wgpu::Error) + Send + Sync + 'static>;

/// Past this many recorded dispatches the context's own encoder is submitted
/// anyway, so one long computation does not hold an unbounded command list.
pub const DEFAULT_MAX_PENDING_DISPATCHES: usize = 512;

/// Options of a [`Context`](super::Context). `Default` is what the CLI does
/// with no `LATENTACT_*` variables set.
#[derive(Clone)]
pub struct ContextOptions {
    /// A substring of the adapter name, case-insensitive (`LATENTACT_ADAPTER`);
    /// `None`: the high-performance default. Only for contexts that open their
    /// own device ([`Context::with_options`](super::Context::with_options)).
    pub adapter: Option<String>,
    /// Backends the context's own instance may use (`WGPU_BACKEND`; default
    /// Vulkan and Metal). Ignored by `from_device`.
    pub backends: wgpu::Backends,
    /// Instance flags of the context's own instance (`WGPU_DEBUG`,
    /// `WGPU_VALIDATION`, ...). Ignored by `from_device`.
    pub instance_flags: wgpu::InstanceFlags,
    /// Forces the kernel-variant family (kernels pick their variant from the
    /// adapter kind: CPU variants lean on registers and subgroups, GPU
    /// variants on shared-memory tiles). `None`: from the adapter's device type.
    pub kind: Option<AdapterKind>,
    /// Kernel variants forced per family (`LATENTACT_VARIANT=matmul=tiled`,
    /// `latentact bench --variant`); every other family picks its own. A
    /// context whose adapter cannot run one of them fails to build.
    pub variants: VariantOverrides,
    /// Time each kernel (`LATENTACT_PROFILE=1`, or `alone`): GPU timestamps
    /// around each pass where the device has them, else each dispatch waited
    /// for on its own ([`ProfileMode`]); read with `Context::take_profile`.
    pub profile: ProfileMode,
    /// Keep every wgpu runtime check in shaders, loop bounding included
    /// (`LATENTACT_SAFE_SHADERS=1`).
    pub safe_shaders: bool,
    /// Submit the context's own encoder once this many dispatches are recorded
    /// (0 counts as 1).
    pub max_pending_dispatches: usize,
    /// Called, after the context has recorded it, with every device error that
    /// escapes our error scopes. wgpu keeps one handler per device and cannot
    /// hand back the one it replaces, so a host that had its own handler
    /// passes it here to keep receiving errors.
    pub on_uncaptured_error: Option<ErrorHandler>,
}

impl Default for ContextOptions {
    fn default() -> Self {
        ContextOptions {
            adapter: None,
            backends: if cfg!(target_arch = "wasm32") {
                wgpu::Backends::BROWSER_WEBGPU
            } else {
                wgpu::Backends::VULKAN | wgpu::Backends::METAL
            },
            instance_flags: wgpu::InstanceFlags::default(),
            kind: None,
            variants: VariantOverrides::none(),
            profile: ProfileMode::Off,
            safe_shaders: false,
            max_pending_dispatches: DEFAULT_MAX_PENDING_DISPATCHES,
            on_uncaptured_error: None,
        }
    }
}

impl ContextOptions {
    /// The defaults, overridden by `LATENTACT_ADAPTER`, `LATENTACT_PROFILE=1`,
    /// `LATENTACT_SAFE_SHADERS=1`, `LATENTACT_VARIANT=family=variant,...` and
    /// wgpu's `WGPU_BACKEND` / instance-flag variables. An unknown family or
    /// variant in `LATENTACT_VARIANT` is an error naming the known ones.
    pub fn from_env() -> Result<ContextOptions> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let d = ContextOptions::default();
        Ok(ContextOptions {
            adapter: var("LATENTACT_ADAPTER"),
            backends: wgpu::Backends::from_env().unwrap_or(d.backends),
            instance_flags: d.instance_flags.with_env(),
            profile: ProfileMode::parse(&var("LATENTACT_PROFILE").unwrap_or_default())?,
            safe_shaders: var("LATENTACT_SAFE_SHADERS").is_some_and(|v| v == "1"),
            variants: env_variants(var("LATENTACT_VARIANT"))?,
            ..d
        })
    }
}

/// `LATENTACT_VARIANT`'s overrides, an error naming the variable.
fn env_variants(spec: Option<String>) -> Result<VariantOverrides> {
    let Some(spec) = spec else {
        return Ok(VariantOverrides::none());
    };
    VariantOverrides::parse(&spec).map_err(|e| match e {
        Error::Variant(msg) => Error::Variant(format!("LATENTACT_VARIANT={spec:?}: {msg}")),
        e => e,
    })
}

impl fmt::Debug for ContextOptions {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ContextOptions")
            .field("adapter", &self.adapter)
            .field("backends", &self.backends)
            .field("instance_flags", &self.instance_flags)
            .field("kind", &self.kind)
            .field("variants", &self.variants)
            .field("profile", &self.profile)
            .field("safe_shaders", &self.safe_shaders)
            .field("max_pending_dispatches", &self.max_pending_dispatches)
            .field(
                "on_uncaptured_error",
                &self
                    .on_uncaptured_error
                    .as_ref()
                    .map(|_| "caller's handler"),
            )
            .finish()
    }
}
