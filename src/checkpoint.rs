//! Checkpoints: parameters under PyTorch-style names
//! (`encoder.layers.0.self_attn.in_proj_weight`, ...), optionally stored as
//! f16/bf16, plus the AdamW moments (always f32, under
//! `optimizer.exp_avg.<name>` / `optimizer.exp_avg_sq.<name>`), the step and the
//! RNG state in the safetensors metadata, with a content hash over all of it.
//! Written atomically; loading verifies the hash, checks every name, shape
//! and dtype and reports all mismatches at once.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context as _};
use safetensors::{Dtype, SafeTensors};

use crate::optim::adamw::{AdamW, Moments};
use crate::runtime::Tensor;
use crate::tensor_io::write_atomic;

/// v2 adds the content hash (`content_fnv1a64`); v1 files still load, unverified.
pub const FORMAT: &str = "latentact-checkpoint-v2";
pub const FORMAT_V1: &str = "latentact-checkpoint-v1";
/// Metadata key of the content hash.
pub const HASH_KEY: &str = "content_fnv1a64";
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

/// The counter-based RNG's state (defined beside the RNG, in `nn::dropout`).
pub use crate::nn::dropout::RngState;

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
    let hash = content_hash(
        &meta,
        {
            let mut sorted: Vec<_> = blobs.iter().collect();
            sorted.sort_by(|a, b| a.0.cmp(&b.0));
            sorted.into_iter()
        }
        .map(|(n, d, s, b)| (n.as_str(), *d, s.as_slice(), b.as_slice())),
    );
    meta.insert(HASH_KEY.into(), hash);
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

/// A checkpoint file read and verified (format, content hash), not yet
/// matched against a model: the metadata and each tensor's dtype, shape and
/// bytes. Needs no device, so it is what the fuzz target drives.
pub struct Stored {
    pub meta: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, StoredTensor>,
}

pub struct StoredTensor {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

/// The content hash of a checkpoint: FNV-1a 64 over every metadata entry
/// but the hash itself, then every tensor's name, dtype, shape and bytes,
/// all in name order. Any flipped byte of a tensor or of the metadata
/// (step, RNG, provenance) changes it.
pub fn content_hash<'a>(
    meta: &BTreeMap<String, String>,
    tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> String {
    let mut h = Fnv::new();
    for (k, v) in meta {
        if k != HASH_KEY {
            h.field(k.as_bytes());
            h.field(v.as_bytes());
        }
    }
    for (name, dtype, shape, bytes) in tensors {
        h.field(name.as_bytes());
        h.field(format!("{dtype:?}").as_bytes());
        for d in shape {
            h.bytes(&(*d as u64).to_le_bytes());
        }
        h.field(bytes);
    }
    format!("{:016x}", h.0)
}

struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    /// Length-prefixed, so ("ab", "c") and ("a", "bc") differ.
    fn field(&mut self, b: &[u8]) {
        self.bytes(&(b.len() as u64).to_le_bytes());
        self.bytes(b);
    }
}

/// Parses and verifies checkpoint bytes (`path` names them in errors): a
/// safetensors file without duplicate names, the latentact format tag, and
/// (format v2) a content hash that matches.
pub fn parse(bytes: &[u8], path: &Path) -> anyhow::Result<Stored> {
    parse_with(bytes, path, true)
}

fn damaged(path: &Path, e: &dyn std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: not a valid checkpoint ({e}); the file may be truncated or damaged",
        path.display()
    )
}

/// The tensor names and the metadata of checkpoint bytes, from the header
/// alone: what a loader needs to know how the model was built, without
/// copying any tensor (`parse` checks and copies the rest).
pub fn read_header(
    bytes: &[u8],
    path: &Path,
) -> anyhow::Result<(Vec<String>, BTreeMap<String, String>)> {
    crate::tensor_io::check_header(bytes).map_err(|e| damaged(path, &e))?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| damaged(path, &e))?;
    let meta = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    Ok((header.offset_keys(), meta))
}

/// `parse`, with the content-hash check optional (`verify` false lets the
/// fuzz target reach the checks after it).
pub fn parse_with(bytes: &[u8], path: &Path, verify: bool) -> anyhow::Result<Stored> {
    let (_, meta) = read_header(bytes, path)?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| damaged(path, &e))?;
    let format = meta.get("format").map(|s| s.as_str());
    if format != Some(FORMAT) && format != Some(FORMAT_V1) {
        bail!(
            "{}: not a latentact checkpoint (metadata format is {:?}, expected {FORMAT:?})",
            path.display(),
            meta.get("format")
        );
    }
    let tensors: BTreeMap<String, StoredTensor> = st
        .tensors()
        .into_iter()
        .map(|(name, v)| {
            (
                name,
                StoredTensor {
                    dtype: v.dtype(),
                    shape: v.shape().to_vec(),
                    bytes: v.data().to_vec(),
                },
            )
        })
        .collect();
    match meta.get(HASH_KEY) {
        _ if !verify => {}
        Some(want) => {
            let have = content_hash(
                &meta,
                tensors
                    .iter()
                    .map(|(n, t)| (n.as_str(), t.dtype, t.shape.as_slice(), t.bytes.as_slice())),
            );
            if &have != want {
                bail!(
                    "{}: checkpoint is damaged: its content hash is {have}, the metadata says \
                     {want} (a byte of the weights or metadata changed since it was written)",
                    path.display()
                );
            }
        }
        None if format == Some(FORMAT) => bail!(
            "{}: checkpoint is damaged: format {FORMAT} but no {HASH_KEY} in the metadata",
            path.display()
        ),
        None => eprintln!(
            "warning: {} has no content hash (written before {FORMAT}); its weights are not verified",
            path.display()
        ),
    }
    Ok(Stored { meta, tensors })
}

impl Stored {
    /// The step, RNG state and extra metadata.
    pub fn info(&self, path: &Path) -> anyhow::Result<CheckpointInfo> {
        let parse = |k: &str| -> anyhow::Result<u64> {
            self.meta
                .get(k)
                .map(|v| {
                    v.parse::<u64>().with_context(|| {
                        format!("{}: metadata {k}={v:?} is not a number", path.display())
                    })
                })
                .unwrap_or(Ok(0))
        };
        let seed = parse("rng_seed")?;
        let seed = u32::try_from(seed).with_context(|| {
            format!(
                "{}: metadata rng_seed={seed} does not fit in u32",
                path.display()
            )
        })?;
        let extra = self
            .meta
            .iter()
            .filter_map(|(k, v)| k.strip_prefix("extra.").map(|k| (k.to_string(), v.clone())))
            .collect();
        Ok(CheckpointInfo {
            step: parse("step")?,
            rng: RngState {
                seed,
                offset: parse("rng_offset")?,
            },
            extra,
        })
    }

    /// The names that have optimiser moments (`optimizer.exp_avg.NAME`).
    pub fn moment_names(&self) -> Vec<&str> {
        self.tensors
            .keys()
            .filter_map(|k| k.strip_prefix(EXP_AVG))
            .collect()
    }
}

/// The bytes of the checkpoint file `path` (an error names it).
pub fn read_bytes(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))
}

/// Reads and verifies `path` without loading it into a model.
pub fn read(path: &Path) -> anyhow::Result<(Stored, CheckpointInfo)> {
    let bytes = read_bytes(path)?;
    let stored = parse(&bytes, path)?;
    let info = stored.info(path)?;
    Ok((stored, info))
}

/// `load`, and the checkpoint must have been written for `model`: its
/// `extra.model`, when it has one, must be `model`.
pub fn load_model(
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&mut AdamW>,
    model: &str,
) -> anyhow::Result<CheckpointInfo> {
    load_model_bytes(&read_bytes(path)?, path, params, optimizer, model).map(|(info, _)| info)
}

/// `load_model` of checkpoint bytes already in memory (a web page fetched
/// them; `path` names them in errors). Also returns the parameter values it
/// wrote, by name.
pub fn load_model_bytes(
    bytes: &[u8],
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&mut AdamW>,
    model: &str,
) -> anyhow::Result<(CheckpointInfo, BTreeMap<String, Vec<f32>>)> {
    let stored = parse(bytes, path)?;
    let info = stored.info(path)?;
    if let Some(have) = info.extra.get("model") {
        if have != model {
            bail!(
                "{} was written for model {have}, not {model} (its extra.model is {have:?})",
                path.display()
            );
        }
    }
    load_stored(&stored, info, path, params, optimizer)
}

/// Loads `path` into the existing `params` (and optimiser, when given),
/// after checking the content hash, that every expected name is present
/// with the same shape, that nothing unexpected is there, and that every
/// dtype is a float. The optimiser moments are those stored: every
/// parameter that had been updated has them, parameters that are not
/// trained (frozen buffers, or none updated yet) need none.
pub fn load(
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&mut AdamW>,
) -> anyhow::Result<CheckpointInfo> {
    let (stored, info) = read(path)?;
    load_stored(&stored, info, path, params, optimizer).map(|(info, _)| info)
}

fn load_stored(
    stored_file: &Stored,
    info: CheckpointInfo,
    path: &Path,
    params: &BTreeMap<String, Tensor>,
    optimizer: Option<&mut AdamW>,
) -> anyhow::Result<(CheckpointInfo, BTreeMap<String, Vec<f32>>)> {
    let meta = &stored_file.meta;
    let stored = &stored_file.tensors;
    let shapes: BTreeMap<String, Vec<usize>> = params
        .iter()
        .map(|(n, t)| (n.clone(), t.shape().to_vec()))
        .collect();
    let problems = stored_file.problems(&shapes);
    if !problems.is_empty() {
        bail!(
            "{}: checkpoint does not match the model:\n  {}",
            path.display(),
            problems.join("\n  ")
        );
    }
    // Decode everything before writing anything, so a bad value leaves the model untouched.
    let decoded: Vec<Vec<f32>> = params
        .keys()
        .map(|name| decode(&stored[name], name, path))
        .collect::<anyhow::Result<_>>()?;
    let mut moments = Vec::new();
    if optimizer.is_some() && meta.contains_key("optimizer") {
        for name in stored_file.moment_names() {
            let m = decode(&stored[&format!("{EXP_AVG}{name}")], name, path)?;
            let v = decode(&stored[&format!("{EXP_AVG_SQ}{name}")], name, path)?;
            moments.push((name.to_string(), m, v));
        }
    }
    for (t, values) in params.values().zip(&decoded) {
        t.write(values)?;
    }
    if let Some(opt) = optimizer {
        if meta.contains_key("optimizer") {
            let step = meta
                .get("optimizer_step")
                .map(String::as_str)
                .unwrap_or("0");
            opt.step = step.parse().with_context(|| {
                format!(
                    "{}: metadata optimizer_step={step:?} is not a number",
                    path.display()
                )
            })?;
            opt.state.clear();
            for (name, m, v) in moments {
                let t = &params[&name];
                let ctx = t.ctx();
                let m = Tensor::from_slice(ctx, &m, t.shape())?;
                let v = Tensor::from_slice(ctx, &v, t.shape())?;
                opt.state.insert(name, Moments { m, v });
            }
        }
    }
    let values = params.keys().cloned().zip(decoded).collect();
    Ok((info, values))
}

impl Stored {
    /// Every way the stored tensors differ from a model with parameters
    /// `params` (name → shape): missing, unexpected, misshapen or non-float
    /// parameters, and optimiser moments that name no parameter, have the
    /// wrong shape or dtype, or lack their pair. Empty when it matches.
    pub fn problems(&self, params: &BTreeMap<String, Vec<usize>>) -> Vec<String> {
        let stored = &self.tensors;
        let mut problems = Vec::new();
        for (name, t) in params {
            match stored.get(name) {
                None => problems.push(format!("missing parameter {name:?} {:?}", t.as_slice())),
                Some(view) => {
                    if view.shape != *t {
                        problems.push(format!(
                            "parameter {name:?}: checkpoint has shape {:?}, model expects {:?}",
                            view.shape,
                            t.as_slice()
                        ));
                    }
                    if !matches!(view.dtype, Dtype::F32 | Dtype::F16 | Dtype::BF16) {
                        problems.push(format!(
                            "parameter {name:?}: dtype {:?} is not f32/f16/bf16",
                            view.dtype
                        ));
                    }
                }
            }
        }
        for (name, v) in stored {
            let moment_of = name
                .strip_prefix(EXP_AVG)
                .or_else(|| name.strip_prefix(EXP_AVG_SQ));
            match moment_of {
                None if !params.contains_key(name) => problems.push(format!(
                    "unexpected tensor {name:?} (not a parameter of this model)"
                )),
                None => {}
                Some(p) => match params.get(p) {
                    None => problems.push(format!(
                        "unexpected optimiser state {name:?} (not a parameter of this model)"
                    )),
                    Some(t) if v.shape != *t || v.dtype != Dtype::F32 => problems.push(format!(
                        "optimiser state {name:?}: {:?} {:?}, expected F32 {:?}",
                        v.dtype,
                        v.shape,
                        t.as_slice()
                    )),
                    Some(_) => {
                        let pair = if name.starts_with(EXP_AVG_SQ) {
                            format!("{EXP_AVG}{p}")
                        } else {
                            format!("{EXP_AVG_SQ}{p}")
                        };
                        if !stored.contains_key(&pair) {
                            problems.push(format!(
                                "optimiser state {name:?} without its pair {pair:?}"
                            ));
                        }
                    }
                },
            }
        }
        problems
    }
}

/// Decodes a stored float tensor to f32, rejecting non-finite values.
pub fn decode_stored(t: &StoredTensor, name: &str, path: &Path) -> anyhow::Result<Vec<f32>> {
    decode(t, name, path)
}

fn decode(view: &StoredTensor, name: &str, path: &Path) -> anyhow::Result<Vec<f32>> {
    let data = &view.bytes[..];
    let values: Vec<f32> = match view.dtype {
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
