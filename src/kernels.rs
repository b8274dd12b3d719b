//! The registry of every kernel entry point the crate launches, with the
//! layout of its parameters. `tests/params_layout.rs` walks every WGSL file
//! and checks each entry point that binds a uniform against its entry here,
//! so an entry point missing from this list fails that test. Beside it, the
//! kernel families that choose among variants, for the variant override.

use crate::runtime::{FamilyInfo, KernelInfo};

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

/// Every family with kernel variants, which `LATENTACT_VARIANT` and
/// `bench --variant` may force (`matmul=tiled,softmax=rows`).
pub fn variant_families() -> Vec<FamilyInfo> {
    use crate::{autograd, ops};
    vec![
        ops::matmul::MATMUL.info(),
        ops::reduce::REDUCE.info(),
        ops::softmax::SOFTMAX.info(),
        ops::layernorm::LAYERNORM.info(),
        ops::attention::ATTENTION.info(),
        autograd::attention::ATTENTION_BACKWARD.info(),
        ops::conv3d::CONV3D.info(),
        autograd::conv3d::CONV3D_BACKWARD_DX.info(),
        autograd::conv3d::CONV3D_BACKWARD_DW.info(),
        ops::maxpool3d::MAXPOOL3D.info(),
        ops::vq::VQ.info(),
    ]
}
