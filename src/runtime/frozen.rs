//! Frozen weights: a scope in which some tensors are promised not to change,
//! so work derived from them alone (a matmul operand packed into the kernel's
//! layout) is done once and reused. Diffusion sampling runs its denoiser 50 to
//! 1 000 times on the same parameters and repacked every Linear weight each
//! time, and sliced attention's q, k and v weights out of one tensor each
//! time (docs/performance.md, change 15).
//!
//! Tensors are known by their buffer's address. The scope holds a clone of
//! each frozen tensor, so none of those buffers can be freed and its address
//! handed to a new tensor while the scope lasts.

use super::tensor::Tensor;
use super::{Context, Result};
use std::collections::HashMap;

/// The first entries of [`Context::derived_from_frozen`]'s keys.
pub(crate) const DERIVED_PACK: usize = 1;
pub(crate) const DERIVED_SLICE: usize = 2;

/// What a scope caches: results keyed by (source buffer, the caller's key).
#[derive(Default)]
pub(crate) struct FrozenWeights {
    frozen: HashMap<usize, Tensor>,
    derived: HashMap<(usize, [usize; 8]), Tensor>,
    hits: u64,
}

impl Context {
    /// Runs `f` with `tensors` frozen: inside, what the kernels derive from
    /// one of them alone (a packed matmul operand, a slice) is computed once. The caller promises that
    /// nothing writes to them meanwhile (`Tensor::write` on one fails). A
    /// scope inside another runs `f` in the outer one.
    pub fn with_frozen<'a, R>(
        &self,
        tensors: impl IntoIterator<Item = &'a Tensor>,
        f: impl FnOnce() -> R,
    ) -> R {
        let mut slot = self.frozen.lock().unwrap();
        if slot.is_some() {
            drop(slot);
            return f();
        }
        let frozen = tensors
            .into_iter()
            .map(|t| (t.buffer_address(), t.clone()))
            .collect();
        *slot = Some(FrozenWeights {
            frozen,
            ..Default::default()
        });
        drop(slot);
        // Cleared even if `f` panics, so no later call sees a stale cache.
        struct Clear<'c>(&'c Context);
        impl Drop for Clear<'_> {
            fn drop(&mut self) {
                *self.0.frozen.lock().unwrap() = None;
            }
        }
        let _clear = Clear(self);
        f()
    }

    /// `make()`, or, inside [`Context::with_frozen`] where `src` is frozen,
    /// the tensor an earlier call with the same `src` and `key` made (itself
    /// frozen from then on). `key` must say everything besides `src`'s
    /// contents that `make` depends on; its first entry names the operation,
    /// so two operations' keys never meet.
    pub(crate) fn derived_from_frozen(
        &self,
        src: &Tensor,
        key: [usize; 8],
        make: impl FnOnce() -> Result<Tensor>,
    ) -> Result<Tensor> {
        let address = src.buffer_address();
        {
            let mut slot = self.frozen.lock().unwrap();
            let Some(scope) = slot.as_mut().filter(|s| s.frozen.contains_key(&address)) else {
                drop(slot);
                return make();
            };
            if let Some(t) = scope.derived.get(&(address, key)) {
                scope.hits += 1;
                return Ok(t.clone());
            }
        }
        // Not under the lock: `make` records kernels of its own.
        let made = make()?;
        if let Some(scope) = self.frozen.lock().unwrap().as_mut() {
            scope.derived.insert((address, key), made.clone());
            // Made from frozen data alone, so frozen too: what derives from
            // it in turn (a slice's packed copy) is cached as well.
            scope.frozen.insert(made.buffer_address(), made.clone());
        }
        Ok(made)
    }

    /// Whether `t` is frozen by the current [`Context::with_frozen`] scope.
    pub(crate) fn is_frozen(&self, t: &Tensor) -> bool {
        self.frozen
            .lock()
            .unwrap()
            .as_ref()
            .is_some_and(|s| s.frozen.contains_key(&t.buffer_address()))
    }

    /// How many results the current scope has reused (0 outside one).
    pub fn frozen_hits(&self) -> u64 {
        self.frozen.lock().unwrap().as_ref().map_or(0, |s| s.hits)
    }
}
