//! What a `latentact kernel run` forward needs: the attributes, the named
//! input tensors, and `KernelOp`, the name, description and forward of one
//! op, which each family declares beside its launchers and the op table
//! (`crate::op_table`) registers.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::runtime::{shape_err, Context, Result, Tensor};

/// Attributes given on the command line (`--attr k=v`, `--trans-a`, `--tau` ...).
/// Every lookup is recorded, so that `unused` can name the attributes an op
/// never read (a typo, or one the op does not have) instead of ignoring them.
#[derive(Default, Clone, Debug)]
pub struct Attrs(
    pub BTreeMap<String, String>,
    std::cell::RefCell<std::collections::BTreeSet<String>>,
);

impl Attrs {
    /// `key=value` pairs (`--attr` values); keys and values are trimmed, a
    /// key may appear once, and must be non-empty.
    pub fn parse(pairs: &[String]) -> std::result::Result<Attrs, String> {
        let mut a = Attrs::default();
        for kv in pairs {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("--attr {kv:?} is not key=value"))?;
            let k = k.trim();
            if k.is_empty() {
                return Err(format!("--attr {kv:?} has an empty key"));
            }
            if a.0.contains_key(k) {
                return Err(format!("--attr {k} is given twice"));
            }
            a.set(k, v.trim());
        }
        Ok(a)
    }
    /// Sets attribute `k` to `v`.
    pub fn set(&mut self, k: &str, v: impl ToString) {
        self.0.insert(k.to_string(), v.to_string());
    }
    /// The value of `k`, recording that it was read.
    pub fn get(&self, k: &str) -> Option<&str> {
        self.1.borrow_mut().insert(k.to_string());
        self.0.get(k).map(|s| s.as_str())
    }
    /// Attributes that were given but never read.
    pub fn unused(&self) -> Vec<String> {
        let read = self.1.borrow();
        self.0
            .keys()
            .filter(|k| !read.contains(*k))
            .cloned()
            .collect()
    }
    /// The value of `k`, or `default`.
    pub fn str_or<'a>(&'a self, k: &str, default: &'a str) -> &'a str {
        self.get(k).unwrap_or(default)
    }
    /// `k` as a boolean (absent: false; `true`, `1` or empty: true).
    pub fn bool(&self, k: &str) -> Result<bool> {
        match self.get(k) {
            None | Some("false") | Some("0") => Ok(false),
            Some("true") | Some("1") | Some("") => Ok(true),
            Some(v) => Err(shape_err(
                "attribute",
                format!("{k}={v:?} is not a boolean"),
            )),
        }
    }
    /// `k` parsed as f32, or `default` when absent.
    pub fn f32_or(&self, k: &str, default: f32) -> Result<f32> {
        self.parse_or(k, default)
    }
    /// `k` parsed as u32, or `default` when absent.
    pub fn u32_or(&self, k: &str, default: u32) -> Result<u32> {
        self.parse_or(k, default)
    }
    /// `k` parsed as i64, or `default` when absent.
    pub fn i64_or(&self, k: &str, default: i64) -> Result<i64> {
        self.parse_or(k, default)
    }
    fn parse_or<T: std::str::FromStr>(&self, k: &str, default: T) -> Result<T> {
        match self.get(k) {
            None => Ok(default),
            Some(v) => v.parse().map_err(|_| {
                shape_err(
                    "attribute",
                    format!("{k}={v:?} is not a valid {}", std::any::type_name::<T>()),
                )
            }),
        }
    }
    /// `k` as an axis of a tensor of `shape`, PyTorch-style: negative values
    /// count from the end (-1 is the last axis); `default` when absent.
    pub fn axis_or(&self, op: &str, k: &str, default: i64, shape: &[usize]) -> Result<usize> {
        let axis = self.i64_or(k, default)?;
        super::reduce::resolve_axis(op, shape, axis as isize)
    }
    /// A comma-separated list of axes of a tensor of `shape` (negative ones
    /// count from the end), e.g. `perm=0,-1,1`.
    pub fn axis_list(&self, op: &str, k: &str, shape: &[usize]) -> Result<Option<Vec<usize>>> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        v.split(',')
            .map(|s| {
                let a: i64 = s.trim().parse().map_err(|_| {
                    shape_err("attribute", format!("{k}={v:?} is not a list of integers"))
                })?;
                super::reduce::resolve_axis(op, shape, a as isize)
            })
            .collect::<Result<Vec<_>>>()
            .map(Some)
    }
    /// A comma-separated list of integers, e.g. `repeats=2,1,3`.
    pub fn usize_list(&self, k: &str) -> Result<Option<Vec<usize>>> {
        match self.get(k) {
            None => Ok(None),
            Some(v) => v
                .split(',')
                .map(|s| s.trim().parse::<usize>())
                .collect::<std::result::Result<Vec<_>, _>>()
                .map(Some)
                .map_err(|_| {
                    shape_err("attribute", format!("{k}={v:?} is not a list of integers"))
                }),
        }
    }
}

/// Named input tensors of one `kernel run`.
pub struct Inputs {
    /// The context the tensors live on.
    pub ctx: Arc<Context>,
    /// The inputs by name.
    pub tensors: BTreeMap<String, Tensor>,
}

impl Inputs {
    /// The input `name` of op `op`, or an error that lists the inputs there are.
    pub fn get(&self, op: &str, name: &str) -> Result<&Tensor> {
        self.tensors.get(name).ok_or_else(|| {
            let have: Vec<&str> = self.tensors.keys().map(|s| s.as_str()).collect();
            shape_err(
                op,
                format!("input tensor {name:?} is missing (the file has {have:?})"),
            )
        })
    }
    /// The input `name`, if given.
    pub fn opt(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }
}

/// The forward of an op that `latentact kernel run` can call by name.
#[derive(Clone, Copy)]
pub struct KernelOp {
    /// The op's name.
    pub name: &'static str,
    /// One line: what it computes, its inputs and its attributes.
    pub about: &'static str,
    /// Runs the op on named inputs and attributes; returns its named outputs.
    #[allow(clippy::type_complexity)]
    pub run: fn(&Inputs, &Attrs) -> Result<Vec<(String, Tensor)>>,
}
