//! The bodies of the fuzz targets in `fuzz/` (cargo-fuzz, libFuzzer), here
//! so that `tests/fuzz_regressions.rs` runs the same code on the kept
//! regression corpus in an ordinary `cargo test`. Each takes arbitrary
//! bytes and must return (an error is fine) without panicking, aborting or
//! allocating without bound. None needs a device.

use std::collections::BTreeMap;
use std::path::Path;

const FUZZ: &str = "fuzz-input";

/// `tensor_io::parse_safetensors` (what `kernel run --in`, `mano lbs` and
/// `predict --image-features` read).
pub fn tensor_io(data: &[u8]) {
    let _ = crate::tensor_io::parse_safetensors(data, Path::new(FUZZ));
}

/// Checkpoints: the verified parse, then (hash check off, so mutations get
/// past it) the metadata, every tensor's decoding and the match against a
/// model whose parameter shapes are the stored ones with the first one
/// altered.
pub fn checkpoint(data: &[u8]) {
    let path = Path::new(FUZZ);
    let _ = crate::checkpoint::parse(data, path);
    let Ok(stored) = crate::checkpoint::parse_with(data, path, false) else {
        return;
    };
    let _ = stored.info(path);
    let _ = stored.moment_names();
    for (name, t) in &stored.tensors {
        let _ = crate::checkpoint::decode_stored(t, name, path);
    }
    let mut shapes: BTreeMap<String, Vec<usize>> = stored
        .tensors
        .iter()
        .filter(|(n, _)| !n.starts_with("optimizer."))
        .map(|(n, t)| (n.clone(), t.shape.clone()))
        .collect();
    let _ = stored.problems(&shapes);
    if let Some(first) = shapes.values_mut().next() {
        first.push(2);
    }
    let _ = stored.problems(&shapes);
}

/// A dataset: input = u32 LE manifest length, the manifest JSON, then the
/// bytes of shard 0. The manifest is parsed and validated; when valid, the
/// shard is parsed against it (its size/checksum check skipped, so
/// mutations reach the tensor checks).
pub fn dataset(data: &[u8]) {
    if data.len() < 4 {
        return;
    }
    let n = u32::from_le_bytes(data[..4].try_into().expect("4 bytes")) as usize;
    let rest = &data[4..];
    let (manifest, shard) = rest.split_at(n.min(rest.len()));
    let path = Path::new(FUZZ);
    let Ok(m) = crate::data::Manifest::parse(manifest, path) else {
        return;
    };
    let _ = crate::data::dataset::parse_shard(shard, path, &m, 0);
}

/// The MANO asset loader and validator.
pub fn mano_asset(data: &[u8]) {
    let _ = crate::mano::ManoAsset::from_bytes(data, FUZZ);
}

/// `kernel run --attr` parsing: one `key=value` per line, then every typed
/// getter on every key, and the unused-attribute report.
pub fn kernel_attrs(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let pairs: Vec<String> = text.lines().map(str::to_string).collect();
    let Ok(attrs) = crate::ops::registry::Attrs::parse(&pairs) else {
        return;
    };
    let keys: Vec<String> = attrs.0.keys().cloned().collect();
    for k in &keys {
        let _ = attrs.bool(k);
        let _ = attrs.f32_or(k, 0.0);
        let _ = attrs.u32_or(k, 0);
        let _ = attrs.i64_or(k, 0);
        let _ = attrs.usize_list(k);
        let _ = attrs.str_or(k, "");
    }
    let _ = attrs.get("absent");
    let _ = attrs.unused();
}

/// A fuzz target's body.
pub type Target = fn(&[u8]);

/// The targets by name (for the regression test and `tools/fuzz.sh`).
pub const TARGETS: [(&str, Target); 5] = [
    ("tensor_io", tensor_io),
    ("checkpoint", checkpoint),
    ("dataset", dataset),
    ("mano_asset", mano_asset),
    ("kernel_attrs", kernel_attrs),
];
