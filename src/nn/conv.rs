//! torch.nn.Conv3d (stride 1, zero padding, optional fused ReLU) and
//! MaxPool3d(kernel 2, stride 2), with PyTorch's parameter names and init.

use std::sync::Arc;

use crate::autograd::{conv3d, Var};
use crate::nn::{init, Bound, HostRng, ParamStore};
use crate::runtime::{Context, Result};

/// torch.nn.Conv3d with a cubic kernel and stride 1.
#[derive(Clone, Debug)]
pub struct Conv3d {
    /// The parameter-name prefix.
    pub name: String,
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// The kernel's edge length k.
    pub kernel: usize,
    /// Zero padding on each side of every spatial axis.
    pub padding: usize,
}

impl Conv3d {
    /// `{name}.weight` `[out, in, k, k, k]` and `{name}.bias` `[out]`, PyTorch's default init.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &Arc<Context>,
        store: &mut ParamStore,
        rng: &mut HostRng,
        name: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: usize,
        padding: usize,
    ) -> Result<Conv3d> {
        let fan_in = in_channels * kernel * kernel * kernel;
        let shape = [out_channels, in_channels, kernel, kernel, kernel];
        let n = shape.iter().product();
        store.add_host(
            ctx,
            &format!("{name}.weight"),
            &init::pytorch_default(rng, n, fan_in),
            &shape,
        )?;
        store.add_host(
            ctx,
            &format!("{name}.bias"),
            &init::pytorch_default(rng, out_channels, fan_in),
            &[out_channels],
        )?;
        Ok(Conv3d {
            name: name.to_string(),
            in_channels,
            out_channels,
            kernel,
            padding,
        })
    }

    /// x [N, Cin, D, H, W] -> [N, Cout, D', H', W'], with ReLU fused when `relu`.
    pub fn forward(&self, p: &Bound, x: &Var, relu: bool) -> Result<Var> {
        let w = p.get(&format!("{}.weight", self.name))?;
        let b = p.get(&format!("{}.bias", self.name))?;
        conv3d::conv3d(x, w, Some(b), self.padding, relu)
    }

    /// `MaxPool3d.forward(&self.forward(p, x, true))` as one tape node
    /// (`autograd::conv3d::conv3d_relu_maxpool`): the same values and
    /// gradients, the ReLU's backward folded into the pool's.
    pub fn forward_relu_pool(&self, p: &Bound, x: &Var) -> Result<Var> {
        let w = p.get(&format!("{}.weight", self.name))?;
        let b = p.get(&format!("{}.bias", self.name))?;
        conv3d::conv3d_relu_maxpool(x, w, Some(b), self.padding)
    }
}

/// MaxPool3d(kernel_size=2, stride=2): no parameters.
#[derive(Clone, Copy, Debug, Default)]
pub struct MaxPool3d;

impl MaxPool3d {
    /// x [B, C, D, H, W] → [B, C, D/2, H/2, W/2], the maximum of each 2³ block.
    pub fn forward(&self, x: &Var) -> Result<Var> {
        conv3d::maxpool3d(x)
    }
}
