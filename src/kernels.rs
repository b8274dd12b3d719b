//! The registry of every kernel entry point the crate launches, with the
//! layout of its parameters. `tests/params_layout.rs` walks every WGSL file
//! and checks each entry point that binds a uniform against its entry here,
//! so an entry point missing from this list fails that test.

use crate::runtime::KernelInfo;

/// Every registered entry point (the models' metrics and the rasterizer's
/// shaders only with the `models` feature).
pub fn registered() -> Vec<KernelInfo> {
    use crate::{autograd, ops, optim};
    let lists: &[&[KernelInfo]] = &[
        ops::attention::KERNELS,
        ops::conv3d::KERNELS,
        ops::diffusion::KERNELS,
        ops::elementwise::KERNELS,
        ops::gumbel::KERNELS,
        ops::layernorm::KERNELS,
        ops::lbs::KERNELS,
        ops::loss::KERNELS,
        ops::matmul::KERNELS,
        ops::maxpool3d::KERNELS,
        ops::reduce::KERNELS,
        ops::shape::KERNELS,
        ops::softmax::KERNELS,
        ops::vq::KERNELS,
        ops::vq_ema::KERNELS,
        autograd::attention::KERNELS,
        autograd::conv3d::KERNELS,
        autograd::layernorm::KERNELS,
        autograd::lbs::KERNELS,
        autograd::reduce::KERNELS,
        autograd::shape::KERNELS,
        autograd::softmax::KERNELS,
        optim::adamw::KERNELS,
        #[cfg(feature = "models")]
        crate::metrics::KERNELS,
        #[cfg(feature = "models")]
        crate::render::rasterizer::KERNELS,
    ];
    lists.iter().flat_map(|l| l.iter().copied()).collect()
}
