//! Time per kernel (`LATENTACT_PROFILE`, [`ContextOptions::profile`](super::ContextOptions)).
//!
//! Two ways to charge time to a kernel:
//! - [`ProfileMode::Timestamps`], where the device has `TIMESTAMP_QUERY`:
//!   every compute pass writes a GPU timestamp at its start and at its end,
//!   and the work is submitted as it is without profiling, so the dispatches
//!   run back to back as in a normal run. The time from one pass's end to the
//!   next one's start, within a submit, is what the driver spends between
//!   dispatches; it gets its own row, [`BETWEEN_DISPATCHES`].
//! - [`ProfileMode::Alone`]: every dispatch is submitted and waited for on
//!   its own and charged its wall time (submit and wait included). For
//!   adapters without timestamps; it overstates small kernels.

use std::collections::HashMap;

use super::{Error, Result};

/// The row that collects the device time between consecutive dispatches.
pub const BETWEEN_DISPATCHES: &str = "(between dispatches)";

/// How kernels are timed, if at all.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ProfileMode {
    /// No timing (the default).
    #[default]
    Off,
    /// Each dispatch submitted and waited for on its own.
    Alone,
    /// GPU timestamps around every pass of a normal run (falls back to
    /// `Alone` on a device without `TIMESTAMP_QUERY`).
    Timestamps,
}

impl ProfileMode {
    /// `LATENTACT_PROFILE`'s values: `0`/`off`, `1`/`timestamps`, `alone`.
    pub fn parse(s: &str) -> Result<ProfileMode> {
        match s {
            "" | "0" | "off" => Ok(ProfileMode::Off),
            "1" | "timestamps" => Ok(ProfileMode::Timestamps),
            "alone" => Ok(ProfileMode::Alone),
            other => Err(Error::Setting(format!(
                "LATENTACT_PROFILE={other:?}: expected 0, 1 (timestamps) or alone"
            ))),
        }
    }

    /// The name printed with a profile.
    pub fn describe(self) -> &'static str {
        match self {
            ProfileMode::Off => "off",
            ProfileMode::Alone => "each dispatch run alone, wall time",
            ProfileMode::Timestamps => "GPU timestamps in a normal run",
        }
    }
}

/// One row of a profile: a kernel (pipeline key) or [`BETWEEN_DISPATCHES`].
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileRow {
    /// `source:entry[:CONSTANT=value...]`.
    pub kernel: String,
    /// Dispatches timed.
    pub dispatches: usize,
    /// Seconds charged.
    pub seconds: f64,
}

impl ProfileRow {
    /// The kernel's source file (its family), or the row name itself.
    pub fn family(&self) -> &str {
        self.kernel.split(':').next().unwrap_or(&self.kernel)
    }
}

/// Timestamp queries of the passes recorded since the last submit.
struct Stamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    /// Nanoseconds per timestamp tick.
    period_ns: f64,
    /// Kernel keys of the passes in the current encoder, in order.
    passes: Vec<String>,
}

/// Passes per query set (two queries each, within wgpu's 4096).
const PASSES_PER_SUBMIT: usize = 2048;

/// The counters of a profiling context.
pub(crate) struct Profiler {
    mode: ProfileMode,
    rows: HashMap<String, (usize, f64)>,
    stamps: Option<Stamps>,
}

impl Profiler {
    /// A profiler in `mode` (not `Off`); `Timestamps` becomes `Alone` when the
    /// device lacks `TIMESTAMP_QUERY` (or cannot wait, on the web).
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, mode: ProfileMode) -> Profiler {
        let can_stamp = device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
            && !cfg!(target_arch = "wasm32");
        let stamps = (mode == ProfileMode::Timestamps && can_stamp).then(|| {
            let queries = 2 * PASSES_PER_SUBMIT as u64;
            let buffer = |label, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: queries * 8,
                    usage,
                    mapped_at_creation: false,
                })
            };
            Stamps {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("latentact.profile"),
                    ty: wgpu::QueryType::Timestamp,
                    count: queries as u32,
                }),
                resolve: buffer(
                    "latentact.profile.resolve",
                    wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                ),
                readback: buffer(
                    "latentact.profile.readback",
                    wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                ),
                period_ns: queue.get_timestamp_period() as f64,
                passes: Vec::new(),
            }
        });
        Profiler {
            mode: if stamps.is_some() {
                ProfileMode::Timestamps
            } else {
                ProfileMode::Alone
            },
            rows: HashMap::new(),
            stamps,
        }
    }

    /// The mode in effect.
    pub fn mode(&self) -> ProfileMode {
        self.mode
    }

    /// True when the query set is full and the encoder must be submitted
    /// before another pass is recorded.
    pub fn full(&self) -> bool {
        self.stamps
            .as_ref()
            .is_some_and(|s| s.passes.len() >= PASSES_PER_SUBMIT)
    }

    /// The timestamp writes of the next pass, running kernel `key`.
    pub fn pass_writes(&mut self, key: &str) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let s = self.stamps.as_mut()?;
        let i = s.passes.len() as u32;
        s.passes.push(key.to_string());
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &s.set,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    /// Records the copy of this submit's timestamps into the readback buffer;
    /// true when there are any (then call `collect` after the submit).
    pub fn resolve(&self, encoder: &mut wgpu::CommandEncoder) -> bool {
        let Some(s) = &self.stamps else {
            return false;
        };
        if s.passes.is_empty() {
            return false;
        }
        let queries = 2 * s.passes.len() as u32;
        encoder.resolve_query_set(&s.set, 0..queries, &s.resolve, 0);
        encoder.copy_buffer_to_buffer(&s.resolve, 0, &s.readback, 0, queries as u64 * 8);
        true
    }

    /// Waits for the submitted timestamps and charges each pass's duration to
    /// its kernel and the gaps between passes to [`BETWEEN_DISPATCHES`].
    pub fn collect(&mut self, device: &wgpu::Device) -> Result<()> {
        let Some(s) = &mut self.stamps else {
            return Ok(());
        };
        let passes = std::mem::take(&mut s.passes);
        let bytes = 16 * passes.len() as u64;
        let slice = s.readback.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu {
                op: "reading profile timestamps".into(),
                msg: e.to_string(),
            })?;
        let view = slice
            .get_mapped_range()
            .map_err(|e| Error::Readback(e.to_string()))?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&view[..]);
        drop(view);
        s.readback.unmap();
        let seconds = |t0: u64, t1: u64| t1.saturating_sub(t0) as f64 * s.period_ns * 1e-9;
        for (i, key) in passes.iter().enumerate() {
            let (start, end) = (ticks[2 * i], ticks[2 * i + 1]);
            charge(&mut self.rows, key, seconds(start, end));
            if i > 0 {
                charge(
                    &mut self.rows,
                    BETWEEN_DISPATCHES,
                    seconds(ticks[2 * i - 1], start),
                );
            }
        }
        Ok(())
    }

    /// Charges `seconds` of wall time to `key` (the `Alone` mode).
    pub fn charge_alone(&mut self, key: &str, seconds: f64) {
        charge(&mut self.rows, key, seconds);
    }

    /// The rows so far, most expensive first; the counters restart.
    pub fn take(&mut self) -> Vec<ProfileRow> {
        let mut rows: Vec<ProfileRow> = self
            .rows
            .drain()
            .map(|(kernel, (dispatches, seconds))| ProfileRow {
                kernel,
                dispatches,
                seconds,
            })
            .collect();
        rows.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
        rows
    }
}

fn charge(rows: &mut HashMap<String, (usize, f64)>, key: &str, seconds: f64) {
    let entry = rows.entry(key.to_string()).or_insert((0, 0.0));
    entry.0 += 1;
    entry.1 += seconds;
}

/// Sums rows by kernel family (source file), most expensive first.
pub fn by_family(rows: &[ProfileRow]) -> Vec<ProfileRow> {
    let mut sums: HashMap<&str, (usize, f64)> = HashMap::new();
    for r in rows {
        let e = sums.entry(r.family()).or_insert((0, 0.0));
        e.0 += r.dispatches;
        e.1 += r.seconds;
    }
    let mut out: Vec<ProfileRow> = sums
        .into_iter()
        .map(|(k, (dispatches, seconds))| ProfileRow {
            kernel: k.to_string(),
            dispatches,
            seconds,
        })
        .collect();
    out.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_parse_and_unknown_values_are_errors() {
        assert_eq!(ProfileMode::parse("1").unwrap(), ProfileMode::Timestamps);
        assert_eq!(ProfileMode::parse("alone").unwrap(), ProfileMode::Alone);
        assert_eq!(ProfileMode::parse("0").unwrap(), ProfileMode::Off);
        let e = ProfileMode::parse("yes").unwrap_err().to_string();
        assert!(e.contains("LATENTACT_PROFILE=\"yes\""), "{e}");
    }

    #[test]
    fn families_sum_the_kernels_of_one_source() {
        let row = |k: &str, n, s| ProfileRow {
            kernel: k.into(),
            dispatches: n,
            seconds: s,
        };
        let rows = [
            row("matmul_subgroup.wgsl:matmul_subgroup_32", 3, 0.5),
            row("matmul_subgroup.wgsl:matmul_subgroup_16", 1, 0.25),
            row("softmax.wgsl:softmax:WG=64", 2, 1.0),
            row(BETWEEN_DISPATCHES, 5, 0.1),
        ];
        let fams = by_family(&rows);
        assert_eq!(fams[0], row("softmax.wgsl", 2, 1.0));
        assert_eq!(fams[1], row("matmul_subgroup.wgsl", 4, 0.75));
        assert_eq!(fams[2], row(BETWEEN_DISPATCHES, 5, 0.1));
    }
}
