//! Host-side tensors and safetensors files: read with validation, write
//! atomically (temporary file in the same directory, then rename).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context as _};
use safetensors::{Dtype, SafeTensors};

pub use crate::runtime::HostTensor;

/// Reads every tensor of a safetensors file. Floats (f16, bf16, f32, f64)
/// become f32; integers (u8..i64, bool) become u32 and must be in range.
pub fn read_safetensors(path: &Path) -> anyhow::Result<BTreeMap<String, HostTensor>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_safetensors(&bytes, path)
}

/// `read_safetensors` on bytes already in memory (`path` names them in errors).
pub fn parse_safetensors(
    bytes: &[u8],
    path: &Path,
) -> anyhow::Result<BTreeMap<String, HostTensor>> {
    check_header(bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| anyhow::anyhow!("{}: not a valid safetensors file ({e})", path.display()))?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let shape = view.shape().to_vec();
        let data = view.data();
        let where_ = || {
            format!(
                "{}: tensor {name:?} ({:?} {:?})",
                path.display(),
                view.dtype(),
                view.shape()
            )
        };
        let t = match view.dtype() {
            Dtype::F32 => HostTensor::F32 {
                shape,
                data: bytemuck::pod_collect_to_vec(data),
            },
            Dtype::F64 => HostTensor::F32 {
                shape,
                data: bytemuck::pod_collect_to_vec::<u8, f64>(data)
                    .into_iter()
                    .map(|v| v as f32)
                    .collect(),
            },
            Dtype::F16 => HostTensor::F32 {
                shape,
                data: bytemuck::pod_collect_to_vec::<u8, half::f16>(data)
                    .into_iter()
                    .map(f32::from)
                    .collect(),
            },
            Dtype::BF16 => HostTensor::F32 {
                shape,
                data: bytemuck::pod_collect_to_vec::<u8, half::bf16>(data)
                    .into_iter()
                    .map(f32::from)
                    .collect(),
            },
            Dtype::U8 | Dtype::BOOL => HostTensor::U32 {
                shape,
                data: data.iter().map(|&v| v as u32).collect(),
            },
            Dtype::I32 => HostTensor::U32 {
                shape,
                data: to_u32(
                    bytemuck::pod_collect_to_vec::<u8, i32>(data)
                        .into_iter()
                        .map(|v| v as i64),
                    &where_,
                )?,
            },
            Dtype::U32 => HostTensor::U32 {
                shape,
                data: bytemuck::pod_collect_to_vec(data),
            },
            Dtype::I64 => HostTensor::U32 {
                shape,
                data: to_u32(
                    bytemuck::pod_collect_to_vec::<u8, i64>(data).into_iter(),
                    &where_,
                )?,
            },
            other => bail!("{}: unsupported dtype {other:?}", where_()),
        };
        out.insert(name.to_string(), t);
    }
    Ok(out)
}

/// Checks what the `safetensors` crate lets through or reports
/// misleadingly: the 8-byte header length must fit the file, and the header
/// must be a JSON object without duplicate keys (the crate keeps the last
/// of two entries of one name and then reports an "invalid offset").
pub fn check_header(bytes: &[u8]) -> anyhow::Result<()> {
    if bytes.len() < 8 {
        bail!(
            "not a valid safetensors file ({} bytes, shorter than the 8-byte header length)",
            bytes.len()
        );
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    if n > (bytes.len() - 8) as u64 {
        bail!(
            "not a valid safetensors file (the header length {n} exceeds the file's {} bytes; \
             the file may be truncated)",
            bytes.len()
        );
    }
    let header = &bytes[8..8 + n as usize];
    let mut de = serde_json::Deserializer::from_slice(header);
    serde::Deserializer::deserialize_any(&mut de, UniqueKeys)
        .map_err(|e| anyhow::anyhow!("not a valid safetensors file (header: {e})"))?;
    Ok(())
}

/// A serde visitor that walks a JSON value and fails on a repeated key in
/// any object.
struct UniqueKeys;

impl<'de> serde::de::Visitor<'de> for UniqueKeys {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element_seed(UniqueKeys)?.is_some() {}
        Ok(())
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = std::collections::BTreeSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!(
                    "the name {key:?} appears twice"
                )));
            }
            map.next_value_seed(UniqueKeys)?;
        }
        Ok(())
    }
}

impl<'de> serde::de::DeserializeSeed<'de> for UniqueKeys {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

/// Integers to u32. -1, the conventional "none" (MANO's root parent in
/// `kintree_parents`), becomes u32::MAX; any other negative value is an error.
fn to_u32(
    values: impl Iterator<Item = i64>,
    where_: &dyn Fn() -> String,
) -> anyhow::Result<Vec<u32>> {
    values
        .map(|v| match v {
            -1 => Ok(u32::MAX),
            v => u32::try_from(v)
                .map_err(|_| anyhow::anyhow!("{}: value {v} does not fit in u32", where_())),
        })
        .collect()
}

/// Writes tensors as f32/u32 safetensors, atomically.
pub fn write_safetensors(
    path: &Path,
    tensors: &BTreeMap<String, HostTensor>,
) -> anyhow::Result<()> {
    write_atomic(path, &safetensors_bytes(tensors)?)
}

/// Tensors as the bytes of an f32/u32 safetensors file.
pub fn safetensors_bytes(tensors: &BTreeMap<String, HostTensor>) -> anyhow::Result<Vec<u8>> {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(name, t)| {
            let (dtype, shape, bytes): (Dtype, &[usize], &[u8]) = match t {
                HostTensor::F32 { shape, data } => (Dtype::F32, shape, bytemuck::cast_slice(data)),
                HostTensor::U32 { shape, data } => (Dtype::U32, shape, bytemuck::cast_slice(data)),
            };
            let view = safetensors::tensor::TensorView::new(dtype, shape.to_vec(), bytes)
                .map_err(|e| anyhow::anyhow!("tensor {name:?}: {e}"))?;
            Ok((name.clone(), view))
        })
        .collect::<anyhow::Result<_>>()?;
    safetensors::serialize(views, None).context("serialising safetensors")
}

/// Writes `bytes` to a temporary file next to `path` and renames it into
/// place, so a crash never leaves a half-written file under the real name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        use std::io::Write as _;
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes)
            .and_then(|_| f.sync_all())
            .with_context(|| format!("writing {}", tmp.display()))?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// `safetensors::serialize` with `metadata`, with the header's keys in sorted
/// order: safetensors keeps metadata in a `HashMap`, whose order changes from
/// run to run, so the same tensors would otherwise give different bytes (and
/// checksums) each time. Offsets live inside each tensor's entry, so
/// reordering the header leaves the data untouched.
pub fn serialize_sorted<S, V, I>(
    tensors: I,
    metadata: &std::collections::BTreeMap<String, String>,
) -> anyhow::Result<Vec<u8>>
where
    S: AsRef<str> + Ord + std::fmt::Display,
    V: safetensors::View,
    I: IntoIterator<Item = (S, V)>,
{
    let meta = (!metadata.is_empty()).then(|| {
        metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    });
    let bytes = safetensors::serialize(tensors, meta).context("serialising safetensors")?;
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    // serde_json's default map is ordered by key.
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..8 + n]).context("re-reading a safetensors header")?;
    let mut sorted = serde_json::to_vec(&header).context("writing a safetensors header")?;
    while sorted.len() % 8 != 0 {
        sorted.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + sorted.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(sorted.len() as u64).to_le_bytes());
    out.extend_from_slice(&sorted);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}
