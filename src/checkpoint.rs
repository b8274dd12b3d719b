//! Checkpoints: parameters under PyTorch-style names
//! (`encoder.layers.0.self_attn.in_proj_weight`, ...), optionally stored as
//! f16/bf16, plus the AdamW moments (always f32, under
//! `optimizer.exp_avg.<name>` / `optimizer.exp_avg_sq.<name>`), the step and the
//! RNG state in the safetensors metadata. Written atomically; loading checks
//! every name, shape and dtype and reports all mismatches at once.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context as _};
use safetensors::{Dtype, SafeTensors};

use crate::optim::adamw::{AdamW, Moments};
use crate::runtime::Tensor;
use crate::tensor_io::write_atomic;

pub const FORMAT: &str = "latentact-checkpoint-v1";
const EXP_AVG: &str = "optimizer.exp_avg.";
const EXP_AVG_SQ: &str = "optimizer.exp_avg_sq.";

/// How parameters are stored on disk (the device always computes in f32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    F32,
    F16,
    BF16,
}

impl Storage {
    fn dtype(self) -> Dtype {
        match self {
            Storage::F32 => Dtype::F32,
            Storage::F16 => Dtype::F16,
            Storage::BF16 => Dtype::BF16,
        }
    }
    fn encode(self, data: &[f32]) -> Vec<u8> {
        match self {
            Storage::F32 => bytemuck::cast_slice(data).to_vec(),
            Storage::F16 => data
                .iter()
                .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                .collect(),
            Storage::BF16 => data
                .iter()
                .flat_map(|&v| half::bf16::from_f32(v).to_le_bytes())
                .collect(),
        }
    }
}

/// The counter-based RNG's state: everything needed to continue a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RngState {
    pub seed: u32,
    pub offset: u64,
}

/// What a checkpoint holds besides the parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CheckpointInfo {
    pub step: u64,
    pub rng: RngState,
    /// Free-form extra metadata (preset, epoch, best validation loss ...).
    pub extra: BTreeMap<String, String>,
}

/// Writes `params` (name -> tensor), the optimiser state and `info` to `path`.
pub fn save(
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&AdamW>,
    info: &CheckpointInfo,
    storage: Storage,
) -> anyhow::Result<()> {
    let mut blobs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in params {
        let data = t
            .to_vec()
            .with_context(|| format!("reading parameter {name:?}"))?;
        blobs.push((
            name.clone(),
            storage.dtype(),
            t.shape().to_vec(),
            storage.encode(&data),
        ));
    }
    let mut meta: BTreeMap<String, String> = BTreeMap::new();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("param_dtype".into(), format!("{storage:?}").to_lowercase());
    meta.insert("rng_seed".into(), info.rng.seed.to_string());
    meta.insert("rng_offset".into(), info.rng.offset.to_string());
    meta.insert("step".into(), info.step.to_string());
    for (k, v) in &info.extra {
        meta.insert(format!("extra.{k}"), v.clone());
    }
    if let Some(opt) = optimizer {
        meta.insert("optimizer".into(), "adamw".into());
        meta.insert("optimizer_step".into(), opt.step.to_string());
        for (name, Moments { m, v }) in &opt.state {
            for (prefix, t) in [(EXP_AVG, m), (EXP_AVG_SQ, v)] {
                let data = t.to_vec()?;
                blobs.push((
                    format!("{prefix}{name}"),
                    Dtype::F32,
                    t.shape().to_vec(),
                    Storage::F32.encode(&data),
                ));
            }
        }
    }
    let views = blobs
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            let view = safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes)
                .map_err(|e| anyhow::anyhow!("tensor {name:?}: {e}"))?;
            Ok((name.clone(), view))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let bytes =
        crate::tensor_io::serialize_sorted(views, &meta).context("serialising checkpoint")?;
    write_atomic(path, &bytes).with_context(|| format!("writing checkpoint {}", path.display()))
}

/// Loads `path` into the existing `params` (and optimiser, when given),
/// after checking that every expected name is present with the same shape,
/// that nothing unexpected is there, and that every dtype is a float.
pub fn load(
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&mut AdamW>,
) -> anyhow::Result<CheckpointInfo> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a valid checkpoint ({e}); the file may be truncated",
            path.display()
        )
    })?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a valid checkpoint ({e}); the file may be truncated",
            path.display()
        )
    })?;
    let meta = header.metadata().clone().unwrap_or_default();
    if meta.get("format").map(|s| s.as_str()) != Some(FORMAT) {
        bail!(
            "{}: not a latentact checkpoint (metadata format is {:?}, expected {FORMAT:?})",
            path.display(),
            meta.get("format")
        );
    }
    let mut problems = Vec::new();
    let stored: BTreeMap<String, _> = st.tensors().into_iter().collect();
    for (name, t) in params {
        match stored.get(name) {
            None => problems.push(format!("missing parameter {name:?} {:?}", t.shape())),
            Some(view) => {
                if view.shape() != t.shape() {
                    problems.push(format!(
                        "parameter {name:?}: checkpoint has shape {:?}, model expects {:?}",
                        view.shape(),
                        t.shape()
                    ));
                }
                if !matches!(view.dtype(), Dtype::F32 | Dtype::F16 | Dtype::BF16) {
                    problems.push(format!(
                        "parameter {name:?}: dtype {:?} is not f32/f16/bf16",
                        view.dtype()
                    ));
                }
            }
        }
    }
    for name in stored.keys() {
        let is_opt = name.starts_with(EXP_AVG) || name.starts_with(EXP_AVG_SQ);
        if !is_opt && !params.contains_key(name) {
            problems.push(format!(
                "unexpected tensor {name:?} (not a parameter of this model)"
            ));
        }
    }
    if optimizer.is_some() && meta.contains_key("optimizer") {
        for (name, t) in params {
            for prefix in [EXP_AVG, EXP_AVG_SQ] {
                let key = format!("{prefix}{name}");
                match stored.get(&key) {
                    None => problems.push(format!("missing optimiser state {key:?}")),
                    Some(v) if v.shape() != t.shape() || v.dtype() != Dtype::F32 => {
                        problems.push(format!(
                            "optimiser state {key:?}: {:?} {:?}, expected F32 {:?}",
                            v.dtype(),
                            v.shape(),
                            t.shape()
                        ))
                    }
                    _ => {}
                }
            }
        }
    }
    if !problems.is_empty() {
        bail!(
            "{}: checkpoint does not match the model:\n  {}",
            path.display(),
            problems.join("\n  ")
        );
    }
    let parse = |k: &str| -> anyhow::Result<u64> {
        meta.get(k)
            .map(|v| {
                v.parse::<u64>().with_context(|| {
                    format!("{}: metadata {k}={v:?} is not a number", path.display())
                })
            })
            .unwrap_or(Ok(0))
    };
    // Decode everything before writing anything, so a bad value leaves the model untouched.
    let decoded: Vec<Vec<f32>> = params
        .keys()
        .map(|name| decode(&stored[name], name, path))
        .collect::<anyhow::Result<_>>()?;
    for (t, values) in params.values().zip(&decoded) {
        t.write(values)?;
    }
    if let Some(opt) = optimizer {
        if meta.contains_key("optimizer") {
            opt.step = parse("optimizer_step")?;
            opt.state.clear();
            for (name, t) in params {
                let ctx = t.ctx();
                let m = Tensor::from_slice(
                    ctx,
                    &decode(&stored[&format!("{EXP_AVG}{name}")], name, path)?,
                    t.shape(),
                )?;
                let v = Tensor::from_slice(
                    ctx,
                    &decode(&stored[&format!("{EXP_AVG_SQ}{name}")], name, path)?,
                    t.shape(),
                )?;
                opt.state.insert(name.clone(), Moments { m, v });
            }
        }
    }
    let extra = meta
        .iter()
        .filter_map(|(k, v)| k.strip_prefix("extra.").map(|k| (k.to_string(), v.clone())))
        .collect();
    Ok(CheckpointInfo {
        step: parse("step")?,
        rng: RngState {
            seed: parse("rng_seed")? as u32,
            offset: parse("rng_offset")?,
        },
        extra,
    })
}

fn decode(
    view: &safetensors::tensor::TensorView,
    name: &str,
    path: &Path,
) -> anyhow::Result<Vec<f32>> {
    let data = view.data();
    let values: Vec<f32> = match view.dtype() {
        Dtype::F32 => bytemuck::pod_collect_to_vec(data),
        Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, half::f16>(data)
            .into_iter()
            .map(f32::from)
            .collect(),
        Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, half::bf16>(data)
            .into_iter()
            .map(f32::from)
            .collect(),
        other => bail!("{}: tensor {name:?} has dtype {other:?}", path.display()),
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!(
            "{}: tensor {name:?} holds a non-finite value ({}) at element {i}",
            path.display(),
            values[i]
        );
    }
    Ok(values)
}
