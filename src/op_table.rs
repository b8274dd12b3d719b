//! The op table: every op that `latentact kernel run`, `kernel list` and
//! `bench` know, registered once, with its forward (`ops::<family>`), its
//! backward on the tape (`autograd::registry`) or the reason it has none,
//! its reference in the `latentact-reference` crate, and the family's bench
//! cases.
//!
//! Adding an op: a kernel in `kernels/`, its launcher in `src/ops/<family>.rs`
//! (with the `KernelOp` const that parses its inputs and attributes), its
//! backward in `src/autograd/` (with a `GradFn` in `autograd/registry.rs`),
//! its reference in `reference/src/`, a test in `tests/`, and one entry here.
//! A new variant of an existing op (a unary function, a loss kind) needs no
//! entry: its op's entry already reaches it.

use std::sync::Arc;

use crate::autograd::registry::{self as grad, GradFn};
use crate::ops::registry::KernelOp;
use crate::ops::{self, BenchCase};
use crate::runtime::{Context, Result};

/// The backward of an op in `kernel run --backward`.
#[derive(Clone, Copy)]
pub enum Backward {
    /// Runs the op on the tape.
    Tape(GradFn),
    /// The op has none, for this reason.
    None(&'static str),
}

/// A family's benchmark cases.
pub type BenchFn = fn(&Arc<Context>) -> Result<Vec<BenchCase>>;

/// One op of the table.
#[derive(Clone, Copy)]
pub struct Op {
    /// Name, description and forward (inputs and attributes parsed there).
    pub forward: KernelOp,
    /// Its backward, or why it has none.
    pub backward: Backward,
    /// `module::function` of the reference crate that computes the forward,
    /// then the backward where there is one (`reference/src/<module>.rs`).
    pub reference: &'static [&'static str],
    /// The family's bench cases, given on one op of the family.
    pub bench: Option<BenchFn>,
}

impl Op {
    /// The op's name.
    pub fn name(&self) -> &'static str {
        self.forward.name
    }
    /// Why the op has no backward, if it has none.
    pub fn why_no_backward(&self) -> Option<&'static str> {
        match self.backward {
            Backward::Tape(_) => None,
            Backward::None(why) => Some(why),
        }
    }
}

const fn op(
    forward: KernelOp,
    backward: Backward,
    reference: &'static [&'static str],
    bench: Option<BenchFn>,
) -> Op {
    Op {
        forward,
        backward,
        reference,
        bench,
    }
}

use Backward::Tape;

/// The table, family by family (the order of `bench`'s cases), one line
/// per op.
#[rustfmt::skip]
pub const OPS: &[Op] = &[
    op(ops::elementwise::UNARY_OP, Tape(grad::UNARY), &["elementwise::unary", "elementwise::unary_backward"], Some(ops::elementwise::bench_cases)),
    op(ops::elementwise::BINARY_OP, Tape(grad::BINARY), &["elementwise::binary", "elementwise::sum_to_shape"], None),
    op(ops::reduce::SUM_OP, Tape(grad::SUM), &["reduce::reduce", "reduce_backward::sum_backward"], Some(ops::reduce::bench_cases)),
    op(ops::reduce::MEAN_OP, Tape(grad::MEAN), &["reduce::reduce", "reduce_backward::sum_backward"], None),
    op(ops::reduce::MAX_OP, Tape(grad::MAX), &["reduce::reduce", "reduce_backward::max_backward"], None),
    op(ops::softmax::SOFTMAX_OP, Tape(grad::SOFTMAX), &["softmax::softmax", "softmax_backward::backward"], Some(ops::softmax::bench_cases)),
    op(ops::softmax::LOG_SOFTMAX_OP, Tape(grad::LOG_SOFTMAX), &["softmax::log_softmax", "softmax_backward::backward"], None),
    op(ops::layernorm::LAYER_NORM_OP, Tape(grad::LAYER_NORM), &["layernorm::layer_norm", "layernorm_backward::backward"], Some(ops::layernorm::bench_cases)),
    op(ops::matmul::MATMUL_OP, Tape(grad::MATMUL), &["matmul::matmul", "matmul_backward::backward"], Some(ops::matmul::bench_cases)),
    op(ops::attention::ATTENTION_OP, Tape(grad::ATTENTION), &["attention::attention", "attention_backward::backward"], Some(ops::attention::bench_cases)),
    op(ops::conv3d::CONV3D_OP, Tape(grad::CONV3D), &["conv3d::conv3d_strided", "conv3d_backward::conv3d_backward_strided"], Some(ops::conv3d::bench_cases)),
    op(ops::maxpool3d::MAXPOOL3D_OP, Tape(grad::MAXPOOL3D), &["maxpool3d::maxpool3d", "maxpool3d_backward::maxpool3d_backward"], Some(ops::maxpool3d::bench_cases)),
    op(ops::vq::VQ_NEAREST_OP, Tape(grad::VQ_NEAREST), &["vq::nearest", "vq::sq_distances_backward"], Some(ops::vq::bench_cases)),
    op(ops::gumbel::GUMBEL_MAX_OP, Backward::None("its only output is an integer index (the argmax of the perturbed logits), which has no gradient; use gumbel_softmax for a differentiable sample"), &["gumbel::gumbel_max_sample"], Some(ops::gumbel::bench_cases)),
    op(ops::gumbel::GUMBEL_SOFTMAX_OP, Tape(grad::GUMBEL_SOFTMAX), &["gumbel::gumbel_softmax_given", "gumbel::gumbel_softmax_given_backward"], None),
    op(ops::diffusion::NORMAL_OP, Backward::None("its output is noise, which depends on no input"), &["diffusion::normal"], Some(ops::diffusion::bench_cases)),
    op(ops::diffusion::Q_SAMPLE_OP, Tape(grad::Q_SAMPLE), &["diffusion::q_sample"], None),
    op(ops::diffusion::SAMPLER_STEP_OP, Tape(grad::SAMPLER_STEP), &["diffusion::guided", "diffusion::ddpm_step", "diffusion::ddim_step"], None),
    op(ops::lbs::LBS_OP, Tape(grad::LBS), &["lbs::lbs", "lbs_backward::lbs_backward"], Some(ops::lbs::bench_cases)),
    op(ops::shape::GATHER_OP, Tape(grad::GATHER), &["shape::gather", "shape_backward::gather_backward"], Some(ops::shape::bench_cases)),
    op(ops::shape::GATHER_ELEMENTS_OP, Tape(grad::GATHER_ELEMENTS), &["shape::gather_elements", "shape_backward::gather_elements_backward"], None),
    op(ops::shape::TAKE_ALONG_DIM_OP, Tape(grad::TAKE_ALONG_DIM), &["shape::take_along_dim", "shape_backward::take_along_dim_backward"], None),
    op(ops::shape::EMBEDDING_OP, Tape(grad::EMBEDDING), &["shape::embedding", "shape_backward::gather_backward"], None),
    op(ops::shape::CONCAT_OP, Tape(grad::CONCAT), &["shape::concat"], None),
    op(ops::shape::SLICE_OP, Tape(grad::SLICE), &["shape::slice_step", "shape_backward::slice_step_backward"], None),
    op(ops::shape::PERMUTE_OP, Tape(grad::PERMUTE), &["shape::permute"], None),
    op(ops::shape::TRANSPOSE_OP, Tape(grad::TRANSPOSE), &["shape::permute"], None),
    op(ops::shape::REPEAT_OP, Tape(grad::REPEAT), &["shape::repeat", "shape_backward::repeat_backward"], None),
    op(ops::loss::LOSS_OP, Tape(grad::LOSS), &["loss::pointwise_loss", "loss::pointwise_loss_grad"], Some(ops::loss::bench_cases)),
    op(ops::loss::CROSS_ENTROPY_OP, Tape(grad::CROSS_ENTROPY), &["loss::cross_entropy_loss", "loss::cross_entropy_loss_grad"], None),
];

/// Every op, sorted by name (`kernel list`).
pub fn all() -> Vec<Op> {
    let mut ops = OPS.to_vec();
    ops.sort_by_key(|o| o.name());
    ops
}

/// The op called `name`.
pub fn find(name: &str) -> Option<Op> {
    OPS.iter().find(|o| o.name() == name).copied()
}

/// The forward of the op called `name`.
pub fn find_forward(name: &str) -> Option<KernelOp> {
    find(name).map(|o| o.forward)
}

/// The bench cases of every op family, in table order.
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let mut cases = Vec::new();
    for bench in OPS.iter().filter_map(|o| o.bench) {
        cases.extend(bench(ctx)?);
    }
    Ok(cases)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique() {
        let mut names: Vec<&str> = OPS.iter().map(|o| o.name()).collect();
        names.sort();
        let n = names.len();
        names.dedup();
        assert_eq!(names.len(), n, "an op is registered twice");
    }

    /// Each family's bench cases are given once: two ops of one family
    /// carrying them would time the family twice.
    #[test]
    fn bench_fns_are_given_once() {
        let fns: Vec<usize> = OPS
            .iter()
            .filter_map(|o| o.bench)
            .map(|f| f as usize)
            .collect();
        let mut unique = fns.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), fns.len());
    }

    /// Every op names a reference, and each is a public function of that
    /// module of the reference crate.
    #[test]
    fn references_exist() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("reference/src");
        for o in OPS {
            assert!(!o.reference.is_empty(), "{} names no reference", o.name());
            for r in o.reference {
                let (module, function) = r.split_once("::").expect("module::function");
                let path = dir.join(format!("{module}.rs"));
                let text = std::fs::read_to_string(&path)
                    .unwrap_or_else(|e| panic!("{}: {} ({e})", o.name(), path.display()));
                let declared = [format!("pub fn {function}("), format!("pub fn {function}<")];
                assert!(
                    declared.iter().any(|d| text.contains(d.as_str())),
                    "{}: no pub fn {function} in {}",
                    o.name(),
                    path.display()
                );
            }
        }
    }
}
