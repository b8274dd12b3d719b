//! The device context: adapter choice, the device and queue, the buffer pool,
//! the pipeline cache and the command encoder that ops record into.
//!
//! Submission is deferred: every op records a compute pass into the current
//! encoder, and the encoder is submitted only on readback, on `sync()`, or when
//! `MAX_PENDING_DISPATCHES` have piled up. Uploads go through the same encoder
//! (copy from a staging buffer) rather than `queue.write_buffer`, because
//! `write_buffer` would run before the pending dispatches of the same submit and
//! could overwrite a recycled buffer that one of them still reads.
//!
//! A host that owns the device builds the context with [`Context::from_device`]
//! and can have ops record into its own encoder ([`Context::record_into`]).

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::error::{Error, Result};
use super::kernel::{pipeline_key, Kernel, Source};
use super::launch::Launch;
use super::options::ContextOptions;
use super::params::Params;
use super::pool::BufferPool;
use super::profiler::{ProfileMode, ProfileRow, Profiler};
use super::scope::{ErrorScope, Oneshot};
use super::variant::{VariantOverrides, VariantsRan};

/// What kind of adapter we run on: kernels pick their variant from this.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterKind {
    /// A CPU implementation (Mesa lavapipe, SwiftShader): wide SIMD lanes,
    /// scalarised shared memory, expensive barriers.
    Cpu,
    /// A real GPU (discrete, integrated or virtual).
    Gpu,
}

/// A kernel resolved for the pipeline cache: its source, entry, override
/// constants and the key derived from them
/// ([`pipeline_key`](super::kernel::pipeline_key)).
struct Resolved<'a> {
    key: String,
    source: &'a Source,
    entry: &'a str,
    constants: &'a [(&'a str, f64)],
}

impl<'a> Resolved<'a> {
    fn new(source: &'a Source, entry: &'a str, constants: &'a [(&'a str, f64)]) -> Self {
        Resolved {
            key: pipeline_key(source.name, entry, constants),
            source,
            entry,
            constants,
        }
    }
}

struct Pending {
    encoder: Option<wgpu::CommandEncoder>,
    dispatches: usize,
    /// Labels of the ops recorded since the last submit, for error messages.
    ops: Vec<String>,
    /// True while `encoder` is a host's (inside `record_into`): we must not
    /// submit it, and the buffers it uses must not be recycled.
    host_encoder: bool,
    /// Buffers used by commands in a host's encoder. The host submits that
    /// encoder when it likes, so a pool buffer in here is dropped when its
    /// tensor is (wgpu keeps it alive until those commands finish) instead of
    /// going back to the pool, where a later op could overwrite it first.
    in_host_encoder: HashSet<wgpu::Buffer>,
}

/// A device with its queue, the kernels' pipeline cache, a buffer pool and the encoder ops record into (see `Context::from_device` and `Context::record_into`).
pub struct Context {
    /// The wgpu device the kernels run on.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name, driver and device type.
    pub info: wgpu::AdapterInfo,
    /// The device's limits (at least `REQUIRED_LIMITS`).
    pub limits: wgpu::Limits,
    /// The device's features (subgroups are used when present).
    pub features: wgpu::Features,
    /// Which kernel-variant family runs here (CPU-like or GPU-like).
    pub kind: AdapterKind,
    pub(crate) pool: BufferPool,
    /// One slot per kernel key, locked while it compiles, so threads that
    /// want the same pipeline wait for one compile instead of each doing it.
    #[allow(clippy::type_complexity)]
    pipelines: Mutex<HashMap<String, Arc<Mutex<Option<Arc<wgpu::ComputePipeline>>>>>>,
    pending: Mutex<Pending>,
    /// Errors that escaped every error scope (wgpu would otherwise panic).
    uncaptured: Arc<Mutex<Vec<String>>>,
    /// `ContextOptions::safe_shaders`: keep every wgpu runtime check in shaders.
    safe_shaders: bool,
    /// `ContextOptions::profile`: the per-kernel counters.
    profile: Option<Mutex<Profiler>>,
    max_pending_dispatches: usize,
    /// Readbacks so far (`Context::readbacks`).
    readbacks: std::sync::atomic::AtomicU64,
    /// `ContextOptions::variants`, checked against this adapter.
    variants: VariantOverrides,
    /// The variants each family ran, while `record_variants` collects them.
    variants_ran: Mutex<Option<VariantsRan>>,
    /// The current `with_frozen` scope (runtime/frozen.rs).
    pub(crate) frozen: Mutex<Option<super::frozen::FrozenWeights>>,
}

impl Context {
    /// Opens its own device with the options of [`ContextOptions::from_env`]:
    /// the adapter named by `LATENTACT_ADAPTER` (a substring of the adapter
    /// name, case-insensitive), or else the high-performance default.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new() -> Result<Arc<Context>> {
        Self::with_options(ContextOptions::from_env()?)
    }

    /// One context per process, opened on first use with the options of
    /// [`ContextOptions::from_env`] (tests, CLI, benches).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn shared() -> Result<Arc<Context>> {
        static SHARED: std::sync::OnceLock<std::result::Result<Arc<Context>, String>> =
            std::sync::OnceLock::new();
        SHARED
            .get_or_init(|| Context::new().map_err(|e| e.to_string()))
            .clone()
            .map_err(Error::RequestDevice)
    }

    /// Opens its own instance, adapter and device. The device gets the
    /// adapter's full limits and the SUBGROUP / SHADER_F16 features when the
    /// adapter has them.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn with_options(options: ContextOptions) -> Result<Arc<Context>> {
        pollster::block_on(Self::with_options_async(options))
    }

    /// [`Context::with_options`] as a future: the way in on the web, where
    /// nothing may block (on `wasm32` `backends` defaults to the browser's
    /// WebGPU).
    pub async fn with_options_async(options: ContextOptions) -> Result<Arc<Context>> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = options.backends;
        desc.flags = options.instance_flags;
        let instance = wgpu::Instance::new(desc);
        let adapter = match &options.adapter {
            Some(wanted) if !wanted.is_empty() => {
                let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
                let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
                let lower = wanted.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&lower))
                    .ok_or_else(|| Error::AdapterNotFound {
                        wanted: wanted.clone(),
                        available: if names.is_empty() {
                            "none".into()
                        } else {
                            names.join(", ")
                        },
                    })?
            }
            _ => instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                })
                .await
                .map_err(|e| Error::NoAdapter {
                    detail: format!(" ({e})"),
                })?,
        };
        let info = adapter.get_info();
        // wgpu 30's WebGPU backend maps no subgroup feature, and a browser
        // wants `enable f16;` in a shader using f16, which ours do not carry:
        // the web build asks for neither and its kernels pick their portable
        // variants.
        let wanted_features = if cfg!(target_arch = "wasm32") {
            wgpu::Features::empty()
        } else {
            let stamps = if options.profile == ProfileMode::Timestamps {
                wgpu::Features::TIMESTAMP_QUERY
            } else {
                wgpu::Features::empty()
            };
            wgpu::Features::SUBGROUP | wgpu::Features::SHADER_F16 | stamps
        };
        let features = adapter.features() & wanted_features;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("latentact"),
                required_features: features,
                // Our own device: take all the adapter offers.
                required_limits: adapter.limits(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::RequestDevice(e.to_string()))?;
        Self::from_device(device, queue, info, options)
    }

    /// A context on a device the caller owns (a game engine, a renderer, a
    /// web page). The device is used with the limits and features it was
    /// created with: kernels use subgroups only when it has
    /// `Features::SUBGROUP`, and an error names any limit below what the
    /// kernels need ([`REQUIRED_LIMITS`]). `info` is the adapter's
    /// (`adapter.get_info()`; kernels read its subgroup sizes and device type).
    ///
    /// The context installs the device's uncaptured-error handler (wgpu keeps
    /// one per device): pass the host's own as
    /// [`ContextOptions::on_uncaptured_error`] to keep it called. Errors that
    /// escape every error scope surface as an `Error::Gpu` at our next submit,
    /// so one from the host's own work may be reported there too.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        options: ContextOptions,
    ) -> Result<Arc<Context>> {
        let limits = device.limits();
        check_limits(&limits)?;
        let features = device.features();
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        let chained = options.on_uncaptured_error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap().push(e.to_string());
            if let Some(handler) = &chained {
                handler(&e);
            }
        }));
        let kind = options.kind.unwrap_or(match info.device_type {
            wgpu::DeviceType::Cpu => AdapterKind::Cpu,
            _ => AdapterKind::Gpu,
        });
        let variants = options.variants.clone();
        let profile = (options.profile != ProfileMode::Off)
            .then(|| Mutex::new(Profiler::new(&device, &queue, options.profile)));
        let ctx = Arc::new(Context {
            device,
            queue,
            info,
            limits,
            features,
            kind,
            pool: BufferPool::default(),
            pipelines: Mutex::new(HashMap::new()),
            pending: Mutex::new(Pending {
                encoder: None,
                dispatches: 0,
                ops: Vec::new(),
                host_encoder: false,
                in_host_encoder: HashSet::new(),
            }),
            uncaptured,
            safe_shaders: options.safe_shaders,
            profile,
            max_pending_dispatches: options.max_pending_dispatches.max(1),
            readbacks: Default::default(),
            variants,
            variants_ran: Mutex::new(None),
            frozen: Mutex::new(None),
        });
        ctx.variants.check(&ctx)?;
        Ok(ctx)
    }

    /// The variants forced per family ([`ContextOptions::variants`]).
    pub fn variant_overrides(&self) -> &VariantOverrides {
        &self.variants
    }

    /// Runs `f` and returns, beside its result, the kernel variants each
    /// family ran meanwhile (the variant of every `Family::choose`), for a
    /// bench line. Nested calls are not supported: the inner one collects.
    pub fn record_variants<T>(&self, f: impl FnOnce() -> T) -> (T, VariantsRan) {
        *self.variants_ran.lock().unwrap() = Some(VariantsRan::new());
        let out = f();
        let ran = self.variants_ran.lock().unwrap().take().unwrap_or_default();
        (out, ran)
    }

    /// Notes that `family` ran `variant`, while `record_variants` collects.
    pub(crate) fn note_variant(&self, family: &str, variant: &str) {
        if let Some(ran) = self.variants_ran.lock().unwrap().as_mut() {
            let names = ran.entry(family.to_string()).or_default();
            if !names.iter().any(|n| n == variant) {
                names.push(variant.to_string());
            }
        }
    }

    /// Whether the device has subgroup operations.
    pub fn has_subgroups(&self) -> bool {
        self.features.contains(wgpu::Features::SUBGROUP)
    }

    /// "llvmpipe (LLVM 15.0.6, 256 bits) / Mesa 25.0.7" and the like.
    pub fn adapter_name(&self) -> String {
        if self.info.driver_info.is_empty() {
            self.info.name.clone()
        } else {
            format!("{} / {}", self.info.name, self.info.driver_info)
        }
    }

    /// How many readbacks (`Tensor::to_vec`, `item`, their async forms) this
    /// context has run. A web page cannot wait for one, so a path the browser
    /// runs must need none until its result is read; tests count them.
    pub fn readbacks(&self) -> u64 {
        self.readbacks.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// How many buffers the pool has allocated and reused so far.
    pub fn pool_stats(&self) -> super::pool::PoolStats {
        self.pool.stats()
    }

    /// The compute pipeline of `kernel` with override `constants`, compiled
    /// once and cached. Shader and pipeline errors come back as `Error::Gpu`
    /// naming the kernel.
    pub fn pipeline<P: Params>(
        &self,
        kernel: &Kernel<P>,
        constants: &[(&str, f64)],
    ) -> Result<Arc<wgpu::ComputePipeline>> {
        self.pipeline_resolved(&Resolved::new(&kernel.source, kernel.entry, constants))
    }

    fn pipeline_resolved(&self, spec: &Resolved) -> Result<Arc<wgpu::ComputePipeline>> {
        let slot = self
            .pipelines
            .lock()
            .unwrap()
            .entry(spec.key.clone())
            .or_default()
            .clone();
        let mut slot = slot.lock().unwrap();
        if let Some(p) = slot.as_ref() {
            return Ok(p.clone());
        }
        let pipeline = self.compile(spec)?;
        *slot = Some(pipeline.clone());
        Ok(pipeline)
    }

    fn compile(&self, spec: &Resolved) -> Result<Arc<wgpu::ComputePipeline>> {
        // Includes are resolved here, once per pipeline: the cache holds the result.
        let source = super::wgsl::expand(&spec.key, spec.source.text)?;
        let scope = ErrorScope::push(&self.device, wgpu::ErrorFilter::Validation);
        let desc = wgpu::ShaderModuleDescriptor {
            label: Some(&spec.key),
            source: wgpu::ShaderSource::Wgsl(source),
        };
        let module = if self.safe_shaders {
            self.device.create_shader_module(desc)
        } else {
            // SAFETY: every loop in our kernels is bounded by its parameters, so
            // wgpu's injected loop counters (which llvmpipe turns into a masked
            // blend on every accumulator update) are not needed. Bounds checks
            // and integer-division guards stay on.
            let checks = wgpu::ShaderRuntimeChecks {
                force_loop_bounding: false,
                ..wgpu::ShaderRuntimeChecks::checked()
            };
            unsafe { self.device.create_shader_module_trusted(desc, checks) }
        };
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&spec.key),
                layout: None,
                module: &module,
                entry_point: Some(spec.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: spec.constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = scope.pop() {
            return Err(Error::Gpu {
                op: format!("compiling kernel {}", spec.key),
                msg: e.to_string(),
            });
        }
        Ok(Arc::new(pipeline))
    }

    /// Starts a launch of `kernel`:
    /// `ctx.launch(&K).label(..).params(&p).bind(&[..]).grid([..])`.
    pub fn launch<'a, P: Params>(&'a self, kernel: &'a Kernel<P>) -> Launch<'a, P> {
        Launch::new(self, kernel)
    }

    /// Records one dispatch of `kernel` (with override `constants`) into the
    /// current encoder. Binding 0 is the uniform `params` (left out for an
    /// empty `P`, such as `NoParams`); bindings 1.. are `buffers` in order.
    /// `label` names the op and shapes for error messages.
    pub fn dispatch<P: Params>(
        &self,
        label: &str,
        kernel: &Kernel<P>,
        constants: &[(&str, f64)],
        params: &P,
        buffers: &[&wgpu::Buffer],
        workgroups: [u32; 3],
    ) -> Result<()> {
        let spec = Resolved::new(&kernel.source, kernel.entry, constants);
        self.dispatch_bytes(
            label,
            &spec,
            bytemuck::bytes_of(params),
            buffers,
            workgroups,
        )
    }

    /// [`Context::dispatch`] with the parameters as bytes (one copy of the
    /// body for every parameter type).
    fn dispatch_bytes(
        &self,
        label: &str,
        spec: &Resolved,
        params: &[u8],
        buffers: &[&wgpu::Buffer],
        workgroups: [u32; 3],
    ) -> Result<()> {
        let max = self.limits.max_compute_workgroups_per_dimension;
        if workgroups.iter().any(|&w| w > max) {
            return Err(Error::Shape {
                op: label.into(),
                msg: format!("dispatch of {workgroups:?} workgroups exceeds the adapter limit {max} per dimension"),
            });
        }
        if workgroups.contains(&0) {
            return Ok(()); // empty tensor: nothing to do
        }
        let pipeline = self.pipeline_resolved(spec)?;
        let scope = ErrorScope::push(&self.device, wgpu::ErrorFilter::Validation);
        let layout = pipeline.get_bind_group_layout(0);
        let uniform = (!params.is_empty()).then(|| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("latentact.params"),
                    contents: params,
                    usage: wgpu::BufferUsages::UNIFORM,
                })
        });
        let mut entries = Vec::with_capacity(buffers.len() + 1);
        if let Some(u) = &uniform {
            entries.push(wgpu::BindGroupEntry {
                binding: 0,
                resource: u.as_entire_binding(),
            });
        }
        for (i, b) in buffers.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: i as u32 + 1,
                resource: b.as_entire_binding(),
            });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&spec.key),
            layout: &layout,
            entries: &entries,
        });
        if let Some(e) = scope.pop() {
            return Err(Error::Gpu {
                op: label.into(),
                msg: e.to_string(),
            });
        }
        let mut pending = self.pending.lock().unwrap();
        // The host submits its own encoder: no profiling, no early submit.
        let profile = self.profile.as_ref().filter(|_| !pending.host_encoder);
        if profile.is_some_and(|p| p.lock().unwrap().full()) {
            self.submit_locked(&mut pending)?;
        }
        pending.note_buffers(buffers);
        {
            let mut profiler = profile.map(|p| p.lock().unwrap());
            let timestamp_writes = profiler.as_mut().and_then(|p| p.pass_writes(&spec.key));
            let encoder = self.encoder(&mut pending);
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(&spec.key),
                timestamp_writes,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
        }
        pending.dispatches += 1;
        pending.ops.push(label.to_string());
        if pending.host_encoder {
        } else if let Some(profile) =
            profile.filter(|p| p.lock().unwrap().mode() == ProfileMode::Alone)
        {
            // Run this dispatch alone and charge its wall time to its kernel.
            self.submit_locked(&mut pending)?;
            let t = std::time::Instant::now();
            self.wait()?;
            let seconds = t.elapsed().as_secs_f64();
            profile.lock().unwrap().charge_alone(&spec.key, seconds);
        } else if pending.dispatches >= self.max_pending_dispatches {
            self.submit_locked(&mut pending)?;
        }
        Ok(())
    }

    /// With `ContextOptions::profile`, the time per kernel since the last
    /// call, most expensive first (the counters restart). Submits and waits
    /// for pending work first, so all of it is counted. Empty when profiling
    /// is off.
    pub fn take_profile(&self) -> Result<Vec<ProfileRow>> {
        let Some(profile) = &self.profile else {
            return Ok(Vec::new());
        };
        self.sync()?;
        Ok(profile.lock().unwrap().take())
    }

    /// How this context times kernels ([`ProfileMode::Off`] when it does not).
    pub fn profile_mode(&self) -> ProfileMode {
        self.profile
            .as_ref()
            .map_or(ProfileMode::Off, |p| p.lock().unwrap().mode())
    }

    fn encoder<'a>(&self, pending: &'a mut Pending) -> &'a mut wgpu::CommandEncoder {
        pending.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("latentact"),
                })
        })
    }

    /// Records a host-to-device copy of `bytes` into `dst` at `offset`.
    pub(crate) fn upload(&self, dst: &wgpu::Buffer, offset: u64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        // Copies must be multiples of 4 bytes; pad the staging buffer.
        let mut padded;
        let data = if bytes.len().is_multiple_of(4) {
            bytes
        } else {
            padded = bytes.to_vec();
            padded.resize(bytes.len().div_ceil(4) * 4, 0);
            &padded[..]
        };
        let staging = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("latentact.upload"),
                contents: data,
                usage: wgpu::BufferUsages::COPY_SRC,
            });
        let mut pending = self.pending.lock().unwrap();
        pending.note_buffers(&[dst]);
        self.encoder(&mut pending).copy_buffer_to_buffer(
            &staging,
            0,
            dst,
            offset,
            data.len() as u64,
        );
    }

    /// Records a fill of `dst[offset..offset+size]` with zeros.
    pub(crate) fn clear(&self, dst: &wgpu::Buffer, offset: u64, size: u64) {
        let mut pending = self.pending.lock().unwrap();
        pending.note_buffers(&[dst]);
        self.encoder(&mut pending)
            .clear_buffer(dst, offset, Some(size));
    }

    /// Records a device-to-device copy.
    pub(crate) fn copy(
        &self,
        src: &wgpu::Buffer,
        src_off: u64,
        dst: &wgpu::Buffer,
        dst_off: u64,
        size: u64,
    ) {
        let mut pending = self.pending.lock().unwrap();
        pending.note_buffers(&[src, dst]);
        self.encoder(&mut pending)
            .copy_buffer_to_buffer(src, src_off, dst, dst_off, size);
    }

    /// Submits everything recorded so far and waits for the device to finish.
    pub fn sync(&self) -> Result<()> {
        let mut pending = self.pending.lock().unwrap();
        self.submit_locked(&mut pending)?;
        self.wait()
    }

    /// Submits everything recorded so far without waiting, so that work the
    /// host submits afterwards on the same queue sees its results.
    pub fn flush(&self) -> Result<()> {
        let mut pending = self.pending.lock().unwrap();
        self.submit_locked(&mut pending)
    }

    /// Runs `f` with every op recording into the host's `encoder` instead of
    /// the context's own, and returns what `f` returns. Nothing is submitted:
    /// the host submits `encoder` (after `record_into` returns) and the
    /// results are there once that work has run. Work recorded before is
    /// submitted first, so it runs before anything in `encoder`.
    ///
    /// Inside `f`, anything that has to submit fails with
    /// `Error::Recording`: readback (`Tensor::to_vec`, `item`), `sync`,
    /// `flush`. Profiling skips these dispatches. Every thread using this
    /// context records into `encoder` while `f` runs. Buffers the recorded
    /// commands use are not recycled when their tensors drop (so a later op
    /// cannot overwrite them before the host submits); wgpu frees them once
    /// the host's commands are done. Validation errors of the recorded
    /// commands show up when the host submits, through the device's
    /// uncaptured-error handler ([`Context::from_device`]).
    pub fn record_into<T>(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        f: impl FnOnce() -> Result<T>,
    ) -> Result<T> {
        {
            let mut pending = self.pending.lock().unwrap();
            if pending.host_encoder {
                return Err(Error::Recording {
                    op: "Context::record_into".into(),
                    msg: "already recording into a host encoder (record_into does not nest)".into(),
                });
            }
            self.submit_locked(&mut pending)?;
            // Lend the host's encoder to the ops; ours (fresh) waits in its place.
            let ours = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("latentact"),
                });
            pending.encoder = Some(std::mem::replace(encoder, ours));
            pending.host_encoder = true;
        }
        // Hand the encoder back even if `f` panics.
        struct GiveBack<'a> {
            ctx: &'a Context,
            encoder: &'a mut wgpu::CommandEncoder,
        }
        impl Drop for GiveBack<'_> {
            fn drop(&mut self) {
                let mut pending = self.ctx.pending.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(host) = pending.encoder.take() {
                    *self.encoder = host;
                }
                pending.host_encoder = false;
                pending.dispatches = 0;
                pending.ops.clear();
            }
        }
        let _give_back = GiveBack { ctx: self, encoder };
        f()
    }

    /// `flush`, except inside `record_into` (where the host submits).
    pub(crate) fn flush_unless_recording(&self) -> Result<()> {
        let mut pending = self.pending.lock().unwrap();
        if pending.host_encoder {
            return Ok(());
        }
        self.submit_locked(&mut pending)
    }

    /// Forgets `buffer` (the host owns it now: `Tensor::into_buffer`).
    pub(crate) fn release_tracking(&self, buffer: &wgpu::Buffer) {
        let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        pending.in_host_encoder.remove(buffer);
    }

    /// Where a dropped tensor's buffer goes: a pooled one back to the pool,
    /// unless a host's encoder may still use it (see `record_into`); then,
    /// like a host's buffer, it is just dropped.
    pub(crate) fn release(&self, buffer: wgpu::Buffer, pooled: bool) {
        let in_host = self
            .pending
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .in_host_encoder
            .remove(&buffer);
        if pooled && !in_host {
            self.pool.give_back(buffer);
        }
    }

    fn submit_locked(&self, pending: &mut Pending) -> Result<()> {
        pending.refuse_in_host_encoder()?;
        let ops = std::mem::take(&mut pending.ops);
        pending.dispatches = 0;
        if let Some(mut encoder) = pending.encoder.take() {
            let mut profiler = self.profile.as_ref().map(|p| p.lock().unwrap());
            let stamped = profiler.as_ref().is_some_and(|p| p.resolve(&mut encoder));
            let scope = ErrorScope::push(&self.device, wgpu::ErrorFilter::Validation);
            let oom = ErrorScope::push(&self.device, wgpu::ErrorFilter::OutOfMemory);
            self.queue.submit([encoder.finish()]);
            let oom_err = oom.pop();
            let val_err = scope.pop();
            if let (true, Some(p), None, None) = (stamped, profiler.as_mut(), &oom_err, &val_err) {
                p.collect(&self.device)?;
            }
            drop(profiler);
            let summary = summarise_ops(&ops);
            if let Some(e) = oom_err {
                return Err(Error::OutOfMemory {
                    op: summary,
                    msg: e.to_string(),
                });
            }
            if let Some(e) = val_err {
                return Err(Error::Gpu {
                    op: summary,
                    msg: e.to_string(),
                });
            }
        }
        self.take_uncaptured(&ops)
    }

    fn take_uncaptured(&self, ops: &[String]) -> Result<()> {
        let errs = std::mem::take(&mut *self.uncaptured.lock().unwrap());
        if errs.is_empty() {
            Ok(())
        } else {
            Err(Error::Gpu {
                op: summarise_ops(ops),
                msg: errs.join("; "),
            })
        }
    }

    fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu {
                op: "waiting for the device".into(),
                msg: e.to_string(),
            })
    }

    /// Copies `size` bytes of `src` from `offset` back to the host, submitting
    /// all pending work first. Native only: the web cannot wait (there,
    /// [`Context::read_bytes_async`]).
    pub(crate) fn read_bytes(&self, src: &wgpu::Buffer, offset: u64, size: u64) -> Result<Vec<u8>> {
        if cfg!(target_arch = "wasm32") {
            return Err(Error::Readback(
                "a web page cannot wait for the device: read back with Tensor::to_vec_async".into(),
            ));
        }
        if size == 0 {
            return Ok(Vec::new());
        }
        let staging = self.stage_readback(src, offset, size)?;
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|e| Error::Readback(e.to_string()))?
            .map_err(|e| Error::Readback(e.to_string()))?;
        Self::take_mapped(staging, size)
    }

    /// [`Context::read_bytes`] as a future, which natively and on the web
    /// resolves once the copy has run.
    pub(crate) async fn read_bytes_async(
        &self,
        src: &wgpu::Buffer,
        offset: u64,
        size: u64,
    ) -> Result<Vec<u8>> {
        if size == 0 {
            return Ok(Vec::new());
        }
        let staging = self.stage_readback(src, offset, size)?;
        let (tx, mapped) = Oneshot::new();
        staging
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| tx.send(r));
        // Natively the callback runs inside poll; the browser runs it itself.
        #[cfg(not(target_arch = "wasm32"))]
        self.wait()?;
        mapped.await.map_err(|e| Error::Readback(e.to_string()))?;
        self.take_uncaptured(&[])?;
        Self::take_mapped(staging, size)
    }

    /// Submits pending work plus a copy of `src[offset..offset+size]` into a
    /// fresh mappable buffer, and returns that buffer.
    fn stage_readback(&self, src: &wgpu::Buffer, offset: u64, size: u64) -> Result<wgpu::Buffer> {
        self.readbacks
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let padded = size.div_ceil(4) * 4;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("latentact.readback"),
            size: padded,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut pending = self.pending.lock().unwrap();
        // Fail before recording a copy into the host's encoder.
        pending.refuse_in_host_encoder()?;
        self.encoder(&mut pending)
            .copy_buffer_to_buffer(src, offset, &staging, 0, padded);
        self.submit_locked(&mut pending)?;
        Ok(staging)
    }

    /// The first `size` bytes of a mapped staging buffer.
    fn take_mapped(staging: wgpu::Buffer, size: u64) -> Result<Vec<u8>> {
        let view = staging
            .slice(..)
            .get_mapped_range()
            .map_err(|e| Error::Readback(e.to_string()))?;
        let out = view[..size as usize].to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }
}

/// The least a device must offer for every kernel: wgpu's downlevel
/// defaults with the storage buffers our largest kernel binds (9, the LBS
/// backward: one more than WebGPU's default of 8; the test
/// `every_entry_point_fits_the_required_limits` keeps this honest). A host
/// can request exactly these (`DeviceDescriptor::required_limits`); ops that
/// size tiles or batches by the limits use whatever the device has above them.
pub const REQUIRED_LIMITS: wgpu::Limits = wgpu::Limits {
    max_storage_buffers_per_shader_stage: 9,
    ..wgpu::Limits::downlevel_defaults()
};

/// An error naming every limit of `limits` below [`REQUIRED_LIMITS`].
fn check_limits(limits: &wgpu::Limits) -> Result<()> {
    let mut short = Vec::new();
    REQUIRED_LIMITS.check_limits_with_fail_fn(limits, false, |name, need, have| {
        short.push(format!("{name} is {have}, kernels need {need}"));
    });
    if short.is_empty() {
        Ok(())
    } else {
        Err(Error::DeviceLimits(short.join("; ")))
    }
}

impl Pending {
    /// Inside `record_into` nothing may submit: the host's encoder is the
    /// host's to submit.
    fn refuse_in_host_encoder(&self) -> Result<()> {
        if self.host_encoder {
            return Err(Error::Recording {
                op: summarise_ops(&self.ops),
                msg: "this needs a submit (a readback, sync or flush), but ops are recording \
                      into the host's encoder: read back after record_into returns and the \
                      host has submitted its encoder"
                    .into(),
            });
        }
        Ok(())
    }

    /// Remembers the buffers that commands in a host's encoder use.
    fn note_buffers(&mut self, buffers: &[&wgpu::Buffer]) {
        if self.host_encoder {
            self.in_host_encoder
                .extend(buffers.iter().map(|&b| b.clone()));
        }
    }
}

fn summarise_ops(ops: &[String]) -> String {
    match ops.len() {
        0 => "submit".into(),
        1..=4 => format!("submit of [{}]", ops.join(", ")),
        n => format!(
            "submit of {n} ops [{}, ... {}]",
            ops[..3].join(", "),
            ops[n - 1]
        ),
    }
}

/// Splits `n` workgroups over x and y so that neither exceeds 65535. Kernels
/// recover the flat id as `wid.x + wid.y * nwg.x` and bound-check against n.
pub fn grid_1d(n: u32) -> [u32; 3] {
    const MAX: u32 = 65535;
    if n <= MAX {
        [n, 1, 1]
    } else {
        let y = n.div_ceil(MAX);
        [n.div_ceil(y), y, 1]
    }
}
