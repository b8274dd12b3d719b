//! Parameters by PyTorch-style name, and their binding to a tape.
//!
//! A `ParamStore` owns the device tensors (updated in place by AdamW). For each
//! training step, `bind(&tape)` turns every parameter into a leaf `Var`;
//! layers look theirs up by name, and after `backward` `grads_for_update`
//! pairs each parameter with its gradient for the optimiser.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::autograd::{Grads, Tape, Var};
use crate::optim::adamw::ParamGrad;
use crate::runtime::{shape_err, Context, Result, Tensor};

/// A model's parameters and buffers by name, as device tensors.
#[derive(Clone, Default)]
pub struct ParamStore {
    /// Every tensor by name, trainable or frozen.
    pub tensors: BTreeMap<String, Tensor>,
    /// Names excluded from optimisation (e.g. a frozen codebook).
    pub frozen: std::collections::BTreeSet<String>,
    /// Host copies of frozen tensors, by name, as they were loaded
    /// ([`ParamStore::keep_host_copies`]): `read` answers from them without a
    /// readback, which a web page cannot wait for.
    host: BTreeMap<String, Vec<f32>>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> ParamStore {
        ParamStore::default()
    }

    /// Registers a parameter; names must be unique.
    pub fn add(&mut self, name: &str, value: Tensor) -> Result<()> {
        if self.tensors.contains_key(name) {
            return Err(shape_err(
                "ParamStore::add",
                format!("parameter {name:?} is registered twice"),
            ));
        }
        self.tensors.insert(name.to_string(), value);
        Ok(())
    }

    /// Registers a parameter initialised from host values.
    pub fn add_host(
        &mut self,
        ctx: &Arc<Context>,
        name: &str,
        values: &[f32],
        shape: &[usize],
    ) -> Result<()> {
        self.add(name, Tensor::from_slice(ctx, values, shape)?)
    }

    /// A learned tensor (positional queries, "unknown" inputs) drawn from
    /// N(0, std²), as `nn.Parameter(torch.randn(..) * std)`.
    pub fn add_learned(
        &mut self,
        ctx: &Arc<Context>,
        rng: &mut crate::nn::HostRng,
        name: &str,
        shape: &[usize],
        std: f64,
    ) -> Result<()> {
        let n = shape.iter().product();
        self.add_host(ctx, name, &rng.normal_vec(n, std), shape)
    }

    /// Keeps `values` (name → the values just written to that tensor) as
    /// host copies of the frozen tensors among them. Only frozen tensors
    /// qualify: nothing updates them after loading, so the copy stays true.
    pub fn keep_host_copies(&mut self, values: BTreeMap<String, Vec<f32>>) {
        self.host = values
            .into_iter()
            .filter(|(name, _)| self.frozen.contains(name) && self.tensors.contains_key(name))
            .collect();
    }

    /// The values of tensor `name` (f32): its host copy when it has one,
    /// else read back from the device.
    pub fn read(&self, name: &str) -> Result<Vec<f32>> {
        match self.host.get(name) {
            Some(v) => Ok(v.clone()),
            None => self.get(name)?.to_vec(),
        }
    }

    /// Whether `read(name)` answers without touching the device.
    pub fn has_host_copy(&self, name: &str) -> bool {
        self.host.contains_key(name)
    }

    /// The tensor `name`, or an error naming it.
    pub fn get(&self, name: &str) -> Result<&Tensor> {
        self.tensors
            .get(name)
            .ok_or_else(|| shape_err("ParamStore", format!("no parameter named {name:?}")))
    }

    /// The total element count of all tensors.
    pub fn num_elements(&self) -> usize {
        self.tensors.values().map(|t| t.numel()).sum()
    }

    /// Every parameter as a leaf of `tape` (frozen ones as constants).
    pub fn bind(&self, tape: &Tape) -> Bound {
        let vars = self
            .tensors
            .iter()
            .map(|(name, t)| {
                let v = if self.frozen.contains(name) {
                    tape.constant(t.clone())
                } else {
                    tape.leaf(t.clone())
                };
                (name.clone(), v)
            })
            .collect();
        Bound { vars }
    }
}

/// The parameters of one step, as tape variables.
pub struct Bound {
    /// Every parameter by name: leaves for trainable ones, constants for frozen ones.
    pub vars: BTreeMap<String, Var>,
}

impl Bound {
    /// The variable of parameter `name`, or an error naming it.
    pub fn get(&self, name: &str) -> Result<&Var> {
        self.vars
            .get(name)
            .ok_or_else(|| shape_err("parameters", format!("no parameter named {name:?}")))
    }

    /// (name, value, gradient) for every parameter that received a gradient.
    pub fn grads_for_update<'a>(&'a self, grads: &'a Grads) -> Vec<ParamGrad<'a>> {
        self.vars
            .iter()
            .filter_map(|(name, v)| {
                grads.get(v).map(|g| ParamGrad {
                    name,
                    value: &v.value,
                    grad: g,
                })
            })
            .collect()
    }
}
