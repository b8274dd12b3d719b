//! The tape: reverse-mode autodiff in one file.
//!
//! Every differentiable op appends a node (op name, input ids, a backward
//! closure holding whatever it saved) to an append-only list, in execution
//! order. `backward(loss)` walks the list in reverse, calling each node's
//! closure with the gradient of its output and accumulating the gradients of
//! its inputs on the device. Node ids are list positions, so "reverse order"
//! is a topological order for free.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::ops::elementwise;
use crate::runtime::{shape_err, Result, Tensor};

/// Given the gradient of a node's output, returns one gradient per input
/// (None where the input needs none).
pub type BackwardFn = Box<dyn FnOnce(&Tensor) -> Result<Vec<Option<Tensor>>> + Send>;

struct Node {
    op: &'static str,
    inputs: Vec<usize>,
    backward: Option<BackwardFn>,
}

#[derive(Default)]
struct TapeState {
    nodes: Vec<Node>,
    /// Depth of nested `no_grad` scopes; ops record nothing while > 0.
    no_grad_depth: usize,
}

/// One forward/backward computation. Make a new tape per training step.
#[derive(Clone, Default)]
pub struct Tape {
    state: Arc<Mutex<TapeState>>,
}

/// A tensor on a tape. `id` is None for constants (no gradient flows to them).
#[derive(Clone)]
pub struct Var {
    /// The forward value.
    pub value: Tensor,
    id: Option<usize>,
    tape: Tape,
}

impl std::fmt::Debug for Var {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Var(#{:?}, {:?})", self.id, self.value)
    }
}

/// Gradients of the leaves, by leaf id.
#[derive(Debug)]
pub struct Grads {
    by_id: HashMap<usize, Tensor>,
}

impl Grads {
    /// The gradient of `v`, if `v` is a leaf that received one.
    pub fn get(&self, v: &Var) -> Option<&Tensor> {
        v.id.and_then(|id| self.by_id.get(&id))
    }
}

impl Tape {
    /// An empty tape with gradients enabled.
    pub fn new() -> Tape {
        Tape::default()
    }

    /// A leaf that receives a gradient (a parameter or an input of interest).
    pub fn leaf(&self, value: Tensor) -> Var {
        let id = self.push("leaf", Vec::new(), None);
        Var {
            value,
            id,
            tape: self.clone(),
        }
    }

    /// A constant: no gradient is computed for it.
    pub fn constant(&self, value: Tensor) -> Var {
        Var {
            value,
            id: None,
            tape: self.clone(),
        }
    }

    /// Whether ops record their backward (false inside `no_grad`).
    pub fn grad_enabled(&self) -> bool {
        self.state.lock().unwrap().no_grad_depth == 0
    }

    /// Runs `f` without recording: results are constants.
    pub fn no_grad<T>(&self, f: impl FnOnce() -> T) -> T {
        self.state.lock().unwrap().no_grad_depth += 1;
        let out = f();
        self.state.lock().unwrap().no_grad_depth -= 1;
        out
    }

    /// The number of recorded nodes.
    pub fn len(&self) -> usize {
        self.state.lock().unwrap().nodes.len()
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn push(
        &self,
        op: &'static str,
        inputs: Vec<usize>,
        backward: Option<BackwardFn>,
    ) -> Option<usize> {
        let mut s = self.state.lock().unwrap();
        if s.no_grad_depth > 0 {
            return None;
        }
        s.nodes.push(Node {
            op,
            inputs,
            backward,
        });
        Some(s.nodes.len() - 1)
    }

    /// Records the result of an op on `inputs`. The backward closure is kept
    /// only when some input carries a gradient and grad mode is on.
    pub fn record(
        &self,
        op: &'static str,
        inputs: &[&Var],
        value: Tensor,
        backward: BackwardFn,
    ) -> Var {
        let ids: Vec<Option<usize>> = inputs.iter().map(|v| v.id).collect();
        if ids.iter().all(|i| i.is_none()) || !self.grad_enabled() {
            return self.constant(value);
        }
        // Inputs without an id are stored as usize::MAX: their gradient is dropped.
        let input_ids = ids.iter().map(|i| i.unwrap_or(usize::MAX)).collect();
        let id = self.push(op, input_ids, Some(backward));
        Var {
            value,
            id,
            tape: self.clone(),
        }
    }

    /// Reverse pass from a one-element `loss`, seeded with d loss = 1.
    pub fn backward(&self, loss: &Var) -> Result<Grads> {
        if loss.value.numel() != 1 {
            return Err(shape_err(
                "backward",
                format!(
                    "loss must have one element, got shape {:?}",
                    loss.value.shape()
                ),
            ));
        }
        let seed = Tensor::full(loss.value.ctx(), 1.0, loss.value.shape());
        self.backward_with(loss, seed)
    }

    /// Reverse pass from `out` seeded with an explicit output gradient.
    pub fn backward_with(&self, out: &Var, grad_out: Tensor) -> Result<Grads> {
        let Some(out_id) = out.id else {
            return Ok(Grads {
                by_id: HashMap::new(),
            });
        };
        if grad_out.shape() != out.value.shape() {
            return Err(shape_err(
                "backward",
                format!(
                    "gradient shape {:?} differs from output shape {:?}",
                    grad_out.shape(),
                    out.value.shape()
                ),
            ));
        }
        // Take the nodes out so closures can run (and record nothing) unlocked.
        let mut nodes = std::mem::take(&mut self.state.lock().unwrap().nodes);
        let mut grads: HashMap<usize, Tensor> = HashMap::new();
        grads.insert(out_id, grad_out);
        let mut leaves = HashMap::new();
        for id in (0..=out_id).rev() {
            let Some(g) = grads.remove(&id) else { continue };
            let node = &mut nodes[id];
            let Some(backward) = node.backward.take() else {
                leaves.insert(id, g); // a leaf: its gradient is a result
                continue;
            };
            let input_grads = backward(&g)
                .map_err(|e| shape_err(format!("backward of {}", node.op), e.to_string()))?;
            if input_grads.len() != node.inputs.len() {
                return Err(shape_err(
                    format!("backward of {}", node.op),
                    format!(
                        "returned {} gradients for {} inputs",
                        input_grads.len(),
                        node.inputs.len()
                    ),
                ));
            }
            for (&input, grad) in node.inputs.iter().zip(input_grads) {
                let Some(grad) = grad else { continue };
                if input == usize::MAX {
                    continue;
                }
                let summed = match grads.remove(&input) {
                    Some(prev) => elementwise::add(&prev, &grad)?,
                    None => grad,
                };
                grads.insert(input, summed);
            }
        }
        Ok(Grads { by_id: leaves })
    }
}

impl Var {
    /// The tape this variable is on.
    pub fn tape(&self) -> &Tape {
        &self.tape
    }
    /// The shape of its value.
    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }
    /// Whether a gradient can flow to it (a leaf, or an op over one).
    pub fn requires_grad(&self) -> bool {
        self.id.is_some()
    }
}
