//! Differentiable conv3d (stride 1, padding, optional bias, fused ReLU) and
//! max-pool3d, and the launchers of their backward kernels
//! (kernels/conv3d_backward_{mask,dx,dw}.wgsl, kernels/maxpool3d_backward.wgsl).
//!
//! conv3d's backward: the ReLU mask from the saved output, then dx (a
//! correlation of the gradient with the flipped, channel-transposed weights)
//! only when x needs a gradient, and dw with db from one two-pass reduction
//! (per-chunk partial sums, then a fixed-order sum over the chunks: no float
//! atomics, the same bits on every run of a given device).

use crate::autograd::Var;
use crate::ops::conv3d::{conv3d_out_shape_strided, conv3d_strided as conv3d_forward};
use crate::ops::maxpool3d::{maxpool3d as maxpool3d_forward, MaxPoolParams};
use crate::ops::shape::slice;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, numel, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const MASK_SOURCE: Source = crate::kernel_source!("conv3d_backward_mask.wgsl");
const DX_SOURCE: Source = crate::kernel_source!("conv3d_backward_dx.wgsl");
const DW_SOURCE: Source = crate::kernel_source!("conv3d_backward_dw.wgsl");
const DW_VOLUMES_SOURCE: Source = crate::kernel_source!("conv3d_backward_dw_volumes.wgsl");
const POOL_SOURCE: Source = crate::kernel_source!("maxpool3d_backward.wgsl");
const WORKGROUP: u32 = 64;
/// Chunks merged per pass of `sum_partials`.
const SUM_GROUP: usize = 64;

crate::params! {
    /// Parameters of the backward kernels (`kernels/common/conv3d_backward_params.wgsl`).
    pub(crate) struct Conv3dBackwardParams = Params {
        n: u32,
        cin: u32,
        cout: u32,
        // Channel blocks of 4: input channels (dx_x4c4, pack_weights_t) or
        // output channels (dw_rows3x3).
        n_blk: u32,
        // Input volume, zero padding on all sides, kernel extent.
        d: u32,
        h: u32,
        w: u32,
        pad: u32,
        kd: u32,
        kh: u32,
        kw: u32,
        // Elements (relu_mask*, pack_weights_t).
        count: u32,
        // Output volume.
        od: u32,
        oh: u32,
        ow: u32,
        // Blocks along x of what an invocation writes or walks.
        n_xb: u32,
        // dw / sum_partials: chunks, rows or columns per chunk, length of one
        // partial row, rows or columns in all.
        n_chunks: u32,
        chunk: u32,
        n_out: u32,
        total: u32,
        // Stride per axis (dx_strided, dw_general).
        sd: u32,
        sh: u32,
        sw: u32,
        _pad: u32,
    }
}

const RELU_MASK: Kernel<Conv3dBackwardParams> = Kernel::new(MASK_SOURCE, "relu_mask");
const RELU_MASK_VEC4: Kernel<Conv3dBackwardParams> = Kernel::new(MASK_SOURCE, "relu_mask_vec4");
const PACK_WEIGHTS_T: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "pack_weights_t");
const DX_X4C4: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "dx_x4c4");
const DX_X16C1: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "dx_x16c1");
const DX_ROWS3X3_C1: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "dx_rows3x3_c1");
const DX_ROWS3X3_C4: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "dx_rows3x3_c4");
const DX_STRIDED: Kernel<Conv3dBackwardParams> = Kernel::new(DX_SOURCE, "dx_strided");
const DW_GENERAL: Kernel<Conv3dBackwardParams> = Kernel::new(DW_SOURCE, "dw_general");
const DW_ROWS3X3: Kernel<Conv3dBackwardParams> = Kernel::new(DW_SOURCE, "dw_rows3x3");
const DW_ROWS8: Kernel<Conv3dBackwardParams> = Kernel::new(DW_SOURCE, "dw_rows8");
const SUM_PARTIALS: Kernel<Conv3dBackwardParams> = Kernel::new(DW_SOURCE, "sum_partials");
const DW_VOLUMES: Kernel<Conv3dBackwardParams> = Kernel::new(DW_VOLUMES_SOURCE, "dw_volumes");
const POOL_K2: Kernel<MaxPoolParams> = Kernel::new(POOL_SOURCE, "maxpool3d_backward_k2");
const POOL_K2_X4: Kernel<MaxPoolParams> = Kernel::new(POOL_SOURCE, "maxpool3d_backward_k2_x4");
const POOL_K2_RELU: Kernel<MaxPoolParams> = Kernel::new(POOL_SOURCE, "maxpool3d_backward_k2_relu");
const POOL_K2_X4_RELU: Kernel<MaxPoolParams> =
    Kernel::new(POOL_SOURCE, "maxpool3d_backward_k2_x4_relu");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    RELU_MASK.info(),
    RELU_MASK_VEC4.info(),
    PACK_WEIGHTS_T.info(),
    DX_X4C4.info(),
    DX_X16C1.info(),
    DX_ROWS3X3_C1.info(),
    DX_ROWS3X3_C4.info(),
    DX_STRIDED.info(),
    DW_GENERAL.info(),
    DW_ROWS3X3.info(),
    DW_ROWS8.info(),
    SUM_PARTIALS.info(),
    DW_VOLUMES.info(),
    POOL_K2.info(),
    POOL_K2_X4.info(),
    POOL_K2_RELU.info(),
    POOL_K2_X4_RELU.info(),
];

/// Kernel variants of the input gradient (see the WGSL header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputGradVariant {
    /// 4 x outputs of 4 input channels per invocation; any shape.
    X4C4,
    /// 16 x outputs of one input channel per invocation; any shape.
    X16C1,
    /// 4 rows of 4 x outputs of one input channel from aligned vec4 loads:
    /// needs KH = KW = 3, padding <= 2 and widths multiple of 4.
    Rows3x3C1,
    /// 2 rows of 4 x outputs of 4 input channels, same needs as Rows3x3C1.
    Rows3x3C4,
    /// The forward's `conv3d_rows8` with the kernel flipped: 2 whole rows
    /// of up to 8 input channels; needs a 3x3x3 kernel, padding 1 and
    /// widths 8.
    Rows8,
}

/// The input gradient's family (`LATENTACT_VARIANT=conv3d_backward_dx=x4c4`).
pub const CONV3D_BACKWARD_DX: Family<InputGradVariant> = Family::new("conv3d_backward_dx");

impl KernelVariant for InputGradVariant {
    fn all() -> &'static [InputGradVariant] {
        &[
            InputGradVariant::X4C4,
            InputGradVariant::X16C1,
            InputGradVariant::Rows3x3C1,
            InputGradVariant::Rows3x3C4,
            InputGradVariant::Rows8,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            InputGradVariant::X4C4 => "x4c4",
            InputGradVariant::X16C1 => "x16c1",
            InputGradVariant::Rows3x3C1 => "rows3x3_c1",
            InputGradVariant::Rows3x3C4 => "rows3x3_c4",
            InputGradVariant::Rows8 => "rows8",
        }
    }

    /// Every adapter runs them all (their limits are shapes: `supports`).
    fn is_supported(self, _: &Context) -> bool {
        true
    }
}

impl InputGradVariant {
    /// Whether this variant handles input width `w`, output width `ow`,
    /// kernel size `[kd, kh, kw]` and `padding`.
    pub fn supports(self, w: usize, ow: usize, kernel: [usize; 3], padding: usize) -> bool {
        let [_, kh, kw] = kernel;
        match self {
            InputGradVariant::X4C4 | InputGradVariant::X16C1 => true,
            InputGradVariant::Rows3x3C1 | InputGradVariant::Rows3x3C4 => {
                kh == 3 && kw == 3 && padding <= 2 && w.is_multiple_of(4) && ow.is_multiple_of(4)
            }
            InputGradVariant::Rows8 => kernel == [3, 3, 3] && padding == 1 && w == 8 && ow == 8,
        }
    }
}

/// Kernel variants of the weight gradient (see the WGSL header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightGradVariant {
    /// One weight element per invocation, any shape.
    General,
    /// 4 output channels x 9 in-plane taps per invocation: needs KH = KW = 3
    /// and input and output widths multiples of 4.
    Rows3x3,
    /// One tap x 4 output channels per invocation over whole volumes
    /// (`conv3d_backward_dw_volumes.wgsl`); any shape, meant for small
    /// volumes (the model's 2^3 and 1^3 layers) on CPU adapters.
    Volumes,
    /// Rows3x3 over whole rows of width-8 volumes (a 3x3 in-plane kernel,
    /// padding 1: input and output widths 8); the CPU default there.
    Rows8,
}

/// The weight gradient's family (`LATENTACT_VARIANT=conv3d_backward_dw=general`).
pub const CONV3D_BACKWARD_DW: Family<WeightGradVariant> = Family::new("conv3d_backward_dw");

impl KernelVariant for WeightGradVariant {
    fn all() -> &'static [WeightGradVariant] {
        &[
            WeightGradVariant::General,
            WeightGradVariant::Rows3x3,
            WeightGradVariant::Volumes,
            WeightGradVariant::Rows8,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            WeightGradVariant::General => "general",
            WeightGradVariant::Rows3x3 => "rows3x3",
            WeightGradVariant::Volumes => "volumes",
            WeightGradVariant::Rows8 => "rows8",
        }
    }

    /// Every adapter runs them all (their limits are shapes: `supports`).
    fn is_supported(self, _: &Context) -> bool {
        true
    }
}

impl WeightGradVariant {
    /// Whether this variant handles input width `w`, output width `ow` and
    /// in-plane kernel size `kh` x `kw`.
    pub fn supports(self, w: usize, ow: usize, kh: usize, kw: usize) -> bool {
        match self {
            WeightGradVariant::General | WeightGradVariant::Volumes => true,
            WeightGradVariant::Rows3x3 => {
                kh == 3 && kw == 3 && w.is_multiple_of(4) && ow.is_multiple_of(4)
            }
            // Widths 8 in and out with a 3-wide kernel means padding 1.
            WeightGradVariant::Rows8 => kh == 3 && kw == 3 && w == 8 && ow == 8,
        }
    }
}

/// The sizes of one convolution, checked.
struct Geometry {
    n: usize,
    cin: usize,
    cout: usize,
    d: usize,
    h: usize,
    w: usize,
    kd: usize,
    kh: usize,
    kw: usize,
    od: usize,
    oh: usize,
    ow: usize,
    pad: usize,
    stride: [usize; 3],
}

impl Geometry {
    /// Checks x and w shapes like the forward, and that `dy` has the output shape.
    fn new(
        op: &str,
        x_shape: &[usize],
        w_shape: &[usize],
        dy: &Tensor,
        pad: usize,
        stride: [usize; 3],
    ) -> Result<Geometry> {
        let out = conv3d_out_shape_strided(x_shape, w_shape, pad, stride)?;
        dy.expect_dtype(op, "dy", DType::F32)?;
        if dy.shape() != out {
            return Err(shape_err(
                op,
                format!("dy {:?} must have the output shape {out:?}", dy.shape()),
            ));
        }
        let too_big = |v: usize| v > i32::MAX as usize;
        if too_big(numel(x_shape)) || too_big(dy.numel()) || too_big(numel(w_shape)) {
            return Err(shape_err(op, "tensor too large for 32-bit indexing"));
        }
        Ok(Geometry {
            n: x_shape[0],
            cin: x_shape[1],
            cout: w_shape[0],
            d: x_shape[2],
            h: x_shape[3],
            w: x_shape[4],
            kd: w_shape[2],
            kh: w_shape[3],
            kw: w_shape[4],
            od: out[2],
            oh: out[3],
            ow: out[4],
            pad,
            stride,
        })
    }

    fn taps(&self) -> usize {
        self.kd * self.kh * self.kw
    }

    /// The kernel parameters; eight of them depend on the entry point.
    #[allow(clippy::too_many_arguments)]
    fn params(
        &self,
        n_blk: usize,
        count: usize,
        n_xb: usize,
        n_chunks: usize,
        chunk: usize,
        n_out: usize,
        total: usize,
    ) -> Conv3dBackwardParams {
        let [sd, sh, sw] = self.stride;
        let u = |v: usize| v as u32;
        Conv3dBackwardParams {
            n: u(self.n),
            cin: u(self.cin),
            cout: u(self.cout),
            n_blk: u(n_blk),
            d: u(self.d),
            h: u(self.h),
            w: u(self.w),
            pad: u(self.pad),
            kd: u(self.kd),
            kh: u(self.kh),
            kw: u(self.kw),
            count: u(count),
            od: u(self.od),
            oh: u(self.oh),
            ow: u(self.ow),
            n_xb: u(n_xb),
            n_chunks: u(n_chunks),
            chunk: u(chunk),
            n_out: u(n_out),
            total: u(total),
            sd: u(sd),
            sh: u(sh),
            sw: u(sw),
            _pad: 0,
        }
    }
}

/// The gradient of relu(pre) from the saved output y: dy where y > 0, else 0.
pub fn relu_mask(dy: &Tensor, y: &Tensor) -> Result<Tensor> {
    let op = format!("conv3d relu backward dy {:?} y {:?}", dy.shape(), y.shape());
    dy.expect_dtype(&op, "dy", DType::F32)?;
    y.expect_dtype(&op, "y", DType::F32)?;
    if dy.shape() != y.shape() {
        return Err(shape_err(&op, "dy and y must have the same shape"));
    }
    let n = dy.numel();
    if n > u32::MAX as usize {
        return Err(shape_err(&op, "tensor too large for 32-bit indexing"));
    }
    let ctx = dy.ctx();
    let out = Tensor::empty(ctx, dy.shape(), DType::F32);
    let (kernel, count) = if n.is_multiple_of(4) {
        (&RELU_MASK_VEC4, n / 4)
    } else {
        (&RELU_MASK, n)
    };
    let params = Conv3dBackwardParams {
        count: count as u32,
        ..Default::default()
    };
    ctx.launch(kernel)
        .label(&op)
        .params(&params)
        .bind(&[y.buffer(), dy.buffer(), out.buffer()])
        .grid(grid_1d((count as u32).div_ceil(WORKGROUP)))?;
    Ok(out)
}

/// dx [N, Cin, D, H, W] of conv3d for the gradient `dy` of its pre-activation
/// output, from the weight [Cout, Cin, KD, KH, KW].
pub fn conv3d_backward_input(
    dy: &Tensor,
    weight: &Tensor,
    x_shape: &[usize],
    padding: usize,
) -> Result<Tensor> {
    conv3d_backward_input_with(dy, weight, x_shape, padding, None)
}

/// `conv3d_backward_input` with a chosen variant (None: the Rows3x3 kernels
/// where they apply, else X16C1 / X4C4; the C1 kernels for Cin <= 2). Asking
/// for a variant that does not support the shape is an error.
pub fn conv3d_backward_input_with(
    dy: &Tensor,
    weight: &Tensor,
    x_shape: &[usize],
    padding: usize,
    variant: Option<InputGradVariant>,
) -> Result<Tensor> {
    let op = format!(
        "conv3d backward input x {x_shape:?} weight {:?} dy {:?} padding {padding}",
        weight.shape(),
        dy.shape()
    );
    weight.expect_dtype(&op, "weight", DType::F32)?;
    let g = Geometry::new(&op, x_shape, weight.shape(), dy, padding, [1, 1, 1])?;
    let ctx = dy.ctx();
    let dx = Tensor::empty(ctx, x_shape, DType::F32);
    if dx.numel() == 0 {
        return Ok(dx);
    }
    let kernel = [g.kd, g.kh, g.kw];
    let rows = InputGradVariant::Rows3x3C1.supports(g.w, g.ow, kernel, padding);
    if let Some(v) = variant.filter(|v| !v.supports(g.w, g.ow, kernel, padding)) {
        let needs = if v == InputGradVariant::Rows8 {
            "a 3x3x3 kernel, padding 1 and widths 8"
        } else {
            "a 3x3 in-plane kernel, padding <= 2 and widths multiple of 4"
        };
        return Err(shape_err(&op, format!("variant {v:?} needs {needs}")));
    }
    let fits = |v: InputGradVariant| v.supports(g.w, g.ow, kernel, padding);
    let variant =
        CONV3D_BACKWARD_DX.choose(ctx, &op, variant, fits, || match (rows, g.cin <= 2) {
            _ if ctx.kind == AdapterKind::Cpu && fits(InputGradVariant::Rows8) => {
                InputGradVariant::Rows8
            }
            (true, true) => InputGradVariant::Rows3x3C1,
            (true, false) => InputGradVariant::Rows3x3C4,
            (false, true) => InputGradVariant::X16C1,
            (false, false) => InputGradVariant::X4C4,
        })?;
    let n_cib = g.cin.div_ceil(4);
    let blocked = matches!(
        variant,
        InputGradVariant::X4C4 | InputGradVariant::Rows3x3C4 | InputGradVariant::Rows8
    );
    let z_blocks = if blocked { n_cib } else { g.cin };
    if z_blocks > ctx.limits.max_compute_workgroups_per_dimension as usize {
        return Err(shape_err(
            &op,
            format!("{} input channels is too many", g.cin),
        ));
    }
    // (kernel, x block width, rows per invocation, whether it reads PAD)
    let (kernel, x_block, rows_per, rows) = match variant {
        InputGradVariant::X4C4 | InputGradVariant::Rows8 => (&DX_X4C4, 4, 1, false),
        InputGradVariant::X16C1 => (&DX_X16C1, 16, 1, false),
        InputGradVariant::Rows3x3C1 => (&DX_ROWS3X3_C1, 4, 4, true),
        InputGradVariant::Rows3x3C4 => (&DX_ROWS3X3_C4, 4, 2, true),
    };
    let n_xb = g.w.div_ceil(x_block);
    let packed_len = n_cib * g.cout * g.taps();
    let params = g.params(z_blocks, packed_len, n_xb, 0, 0, 0, 0);
    let packed = blocked.then(|| Tensor::empty(ctx, &[packed_len, 4], DType::F32));
    if let Some(packed) = &packed {
        ctx.launch(&PACK_WEIGHTS_T)
            .label(&format!("{op} (pack weights)"))
            .params(&params)
            .bind(&[weight.buffer(), packed.buffer()])
            .grid([(packed_len as u32).div_ceil(WORKGROUP), 1, 1])?;
    }
    let w_buf = packed.as_ref().map_or(weight.buffer(), |p| p.buffer());
    if let (InputGradVariant::Rows8, Some(packed)) = (variant, &packed) {
        crate::ops::conv3d::rows8_input_grad(&op, dy, packed, &dx)?;
        return Ok(dx);
    }
    let blocks = (g.n * g.d * g.h.div_ceil(rows_per) * n_xb) as u32;
    let [gx, gy, _] = grid_1d(blocks.div_ceil(WORKGROUP));
    // The row kernels read g through the forward's aligned window with the
    // padding of the flipped kernel, K - 1 - P.
    let pad = [("PAD", (2 - padding.min(2)) as f64)];
    ctx.launch(kernel)
        .label(&op)
        .constants(if rows { &pad } else { &[] })
        .params(&params)
        .bind(&[dy.buffer(), w_buf, dx.buffer()])
        .grid([gx, gy, z_blocks as u32])?;
    Ok(dx)
}

/// dx of the strided conv3d (`ops::conv3d::conv3d_strided`) for the
/// gradient `dy` of its pre-activation output. Stride [1, 1, 1] is
/// `conv3d_backward_input` (its fast variants); any other stride runs
/// `dx_strided`, one invocation per element of dx.
pub fn conv3d_backward_input_strided(
    dy: &Tensor,
    weight: &Tensor,
    x_shape: &[usize],
    padding: usize,
    stride: [usize; 3],
) -> Result<Tensor> {
    if stride == [1, 1, 1] {
        return conv3d_backward_input(dy, weight, x_shape, padding);
    }
    let op = format!(
        "conv3d backward input x {x_shape:?} weight {:?} dy {:?} padding {padding} stride {stride:?}",
        weight.shape(),
        dy.shape()
    );
    weight.expect_dtype(&op, "weight", DType::F32)?;
    let g = Geometry::new(&op, x_shape, weight.shape(), dy, padding, stride)?;
    let ctx = dy.ctx();
    let dx = Tensor::empty(ctx, x_shape, DType::F32);
    let count = dx.numel();
    if count == 0 {
        return Ok(dx);
    }
    ctx.launch(&DX_STRIDED)
        .label(&op)
        .params(&g.params(0, count, 0, 0, 0, 0, 0))
        .bind(&[dy.buffer(), weight.buffer(), dx.buffer()])
        .grid(grid_1d((count as u32).div_ceil(WORKGROUP)))?;
    Ok(dx)
}

/// Invocations the weight-gradient pass aims for: enough to fill the device,
/// few enough that the partial sums stay small.
fn target_invocations(ctx: &Context) -> usize {
    match ctx.kind {
        AdapterKind::Cpu => 2048,
        _ => 16384,
    }
}

/// Splits `total` items into chunks so that `per_chunk_invocations * chunks`
/// is near `target`: (chunks, items per chunk).
fn chunking(total: usize, per_chunk_invocations: usize, target: usize) -> (usize, usize) {
    let want = target
        .div_ceil(per_chunk_invocations.max(1))
        .clamp(1, total.max(1));
    let chunk = total.div_ceil(want).max(1);
    (total.div_ceil(chunk).max(1), chunk)
}

/// Sums partial[c, e] over the chunks c, SUM_GROUP at a time, in order.
fn sum_chunks(op: &str, partial: Tensor, mut n_chunks: usize, n_out: usize) -> Result<Tensor> {
    let ctx = partial.ctx().clone();
    let mut cur = partial;
    while n_chunks > 1 {
        let groups = n_chunks.div_ceil(SUM_GROUP);
        let next = Tensor::empty(&ctx, &[groups * n_out], DType::F32);
        let params = Conv3dBackwardParams {
            n_chunks: n_chunks as u32,
            chunk: SUM_GROUP as u32,
            n_out: n_out as u32,
            ..Default::default()
        };
        ctx.launch(&SUM_PARTIALS)
            .label(&format!("{op} (sum partials)"))
            .params(&params)
            .bind(&[cur.buffer(), next.buffer()])
            .grid(grid_1d(((groups * n_out) as u32).div_ceil(WORKGROUP)))?;
        cur = next;
        n_chunks = groups;
    }
    cur.reshape(&[n_out])
}

/// (dw `[Cout, Cin, KD, KH, KW]`, db `[Cout]`) of conv3d for the gradient `dy`
/// of its pre-activation output and the forward input x.
pub fn conv3d_backward_weight(
    x: &Tensor,
    dy: &Tensor,
    w_shape: &[usize],
    padding: usize,
) -> Result<(Tensor, Tensor)> {
    conv3d_backward_weight_with(x, dy, w_shape, padding, None)
}

/// `conv3d_backward_weight` with a chosen variant (None: Rows3x3 where it
/// applies, else Volumes on CPU adapters and General elsewhere). Asking for a variant that does not support the shape is an error.
pub fn conv3d_backward_weight_with(
    x: &Tensor,
    dy: &Tensor,
    w_shape: &[usize],
    padding: usize,
    variant: Option<WeightGradVariant>,
) -> Result<(Tensor, Tensor)> {
    conv3d_backward_weight_strided_with(x, dy, w_shape, padding, [1, 1, 1], variant)
}

/// (dw, db) of the strided conv3d (`ops::conv3d::conv3d_strided`). A stride
/// other than 1 runs the General variant (the only one that reads the stride).
pub fn conv3d_backward_weight_strided(
    x: &Tensor,
    dy: &Tensor,
    w_shape: &[usize],
    padding: usize,
    stride: [usize; 3],
) -> Result<(Tensor, Tensor)> {
    conv3d_backward_weight_strided_with(x, dy, w_shape, padding, stride, None)
}

/// `conv3d_backward_weight_strided` with a chosen variant; one other than
/// General with a stride other than 1 is an error.
pub fn conv3d_backward_weight_strided_with(
    x: &Tensor,
    dy: &Tensor,
    w_shape: &[usize],
    padding: usize,
    stride: [usize; 3],
    variant: Option<WeightGradVariant>,
) -> Result<(Tensor, Tensor)> {
    let strided = stride != [1, 1, 1];
    let op = format!(
        "conv3d backward weight x {:?} weight {w_shape:?} dy {:?} padding {padding}{}",
        x.shape(),
        dy.shape(),
        if strided {
            format!(" stride {stride:?}")
        } else {
            String::new()
        }
    );
    x.expect_dtype(&op, "x", DType::F32)?;
    let g = Geometry::new(&op, x.shape(), w_shape, dy, padding, stride)?;
    let ctx = x.ctx();
    let rows3x3 = WeightGradVariant::Rows3x3.supports(g.w, g.ow, g.kh, g.kw);
    let rows8 = WeightGradVariant::Rows8.supports(g.w, g.ow, g.kh, g.kw);
    match variant {
        Some(v) if strided && v != WeightGradVariant::General => {
            return Err(shape_err(
                &op,
                format!("variant {v:?} needs stride 1 (only General reads the stride)"),
            ))
        }
        Some(WeightGradVariant::Rows3x3) if !rows3x3 => {
            return Err(shape_err(
                &op,
                "variant Rows3x3 needs a 3x3 in-plane kernel and widths multiple of 4",
            ))
        }
        Some(WeightGradVariant::Rows8) if !rows8 => {
            return Err(shape_err(
                &op,
                "variant Rows8 needs a 3x3 in-plane kernel and widths 8 (padding 1)",
            ))
        }
        _ => {}
    }
    let fits = |v: WeightGradVariant| match v {
        _ if strided => v == WeightGradVariant::General,
        WeightGradVariant::Rows3x3 => rows3x3,
        WeightGradVariant::Rows8 => rows8,
        _ => true,
    };
    let variant = CONV3D_BACKWARD_DW.choose(ctx, &op, variant, fits, || {
        if strided {
            WeightGradVariant::General
        } else if rows8 && ctx.kind == AdapterKind::Cpu {
            WeightGradVariant::Rows8
        } else if rows3x3 {
            WeightGradVariant::Rows3x3
        } else if ctx.kind == AdapterKind::Cpu {
            WeightGradVariant::Volumes
        } else {
            WeightGradVariant::General
        }
    })?;
    let n_w = numel(w_shape);
    let n_out = n_w + g.cout;
    if dy.numel() == 0 {
        let dw = Tensor::zeros(ctx, w_shape);
        return Ok((dw, Tensor::zeros(ctx, &[g.cout])));
    }
    let target = target_invocations(ctx);
    let (partial, n_chunks) = match variant {
        WeightGradVariant::General => {
            let rows = g.n * g.od * g.oh;
            let (n_chunks, chunk) = chunking(rows, n_out, target);
            if n_chunks * n_out > u32::MAX as usize {
                return Err(shape_err(&op, "too many weight elements"));
            }
            let partial = Tensor::empty(ctx, &[n_chunks * n_out], DType::F32);
            ctx.launch(&DW_GENERAL)
                .label(&op)
                .params(&g.params(0, 0, 0, n_chunks, chunk, n_out, rows))
                .bind(&[x.buffer(), dy.buffer(), partial.buffer()])
                .grid(grid_1d(((n_chunks * n_out) as u32).div_ceil(WORKGROUP)))?;
            (partial, n_chunks)
        }
        WeightGradVariant::Rows3x3 | WeightGradVariant::Rows8 => {
            let n_cob = g.cout.div_ceil(4);
            // Rows8's column is a whole row.
            let n_xb = if variant == WeightGradVariant::Rows8 {
                1
            } else {
                g.ow / 4
            };
            let blocks = n_cob * g.cin * g.kd;
            if blocks > ctx.limits.max_compute_workgroups_per_dimension as usize {
                return Err(shape_err(&op, "too many channels for the Rows3x3 variant"));
            }
            let columns = g.n * g.od * n_xb;
            let (n_chunks, chunk) = chunking(columns, blocks, target);
            let partial = Tensor::empty(ctx, &[n_chunks * n_out], DType::F32);
            let [gx, gy, _] = grid_1d((n_chunks as u32).div_ceil(WORKGROUP));
            let kernel = if variant == WeightGradVariant::Rows8 {
                &DW_ROWS8
            } else {
                &DW_ROWS3X3
            };
            ctx.launch(kernel)
                .label(&op)
                .constants(&[("PAD", padding as f64)])
                .params(&g.params(n_cob, 0, n_xb, n_chunks, chunk, n_out, columns))
                .bind(&[x.buffer(), dy.buffer(), partial.buffer()])
                .grid([gx, gy, blocks as u32])?;
            (partial, n_chunks)
        }
        WeightGradVariant::Volumes => {
            let n_cob = g.cout.div_ceil(4);
            let blocks = n_cob * g.cin * g.taps();
            let (n_chunks, chunk) = chunking(g.n, blocks, target);
            if n_chunks * blocks > u32::MAX as usize || n_chunks * n_out > u32::MAX as usize {
                return Err(shape_err(&op, "too many weight elements"));
            }
            let partial = Tensor::empty(ctx, &[n_chunks * n_out], DType::F32);
            ctx.launch(&DW_VOLUMES)
                .label(&op)
                .params(&g.params(n_cob, 0, 0, n_chunks, chunk, n_out, g.n))
                .bind(&[x.buffer(), dy.buffer(), partial.buffer()])
                .grid(grid_1d(((n_chunks * blocks) as u32).div_ceil(WORKGROUP)))?;
            (partial, n_chunks)
        }
    };
    let sums = sum_chunks(&op, partial, n_chunks, n_out)?;
    let dw = slice(&sums, 0, 0, n_w)?.reshape(w_shape)?;
    let db = slice(&sums, 0, n_w, n_out)?;
    Ok((dw, db))
}

/// dx [N, C, D, H, W] of maxpool3d from dy and the forward's indices (both
/// [N, C, D/2, H/2, W/2]). Uses the vec4 variant (one invocation per output
/// pair) when W % 4 == 0.
pub fn maxpool3d_backward(dy: &Tensor, indices: &Tensor, x_shape: &[usize]) -> Result<Tensor> {
    pool_backward(dy, indices, None, x_shape)
}

/// `relu_mask(maxpool3d_backward(dy, indices, x_shape), y)` for the pool of a
/// ReLU output y, from the pooled values (the forward's output, the pooled
/// shape) instead of y: the gradient only reaches each window's argmax, where
/// y is the pooled value. One pass, the same numbers.
pub fn maxpool3d_backward_relu(
    dy: &Tensor,
    indices: &Tensor,
    pooled: &Tensor,
    x_shape: &[usize],
) -> Result<Tensor> {
    pool_backward(dy, indices, Some(pooled), x_shape)
}

fn pool_backward(
    dy: &Tensor,
    indices: &Tensor,
    pooled: Option<&Tensor>,
    x_shape: &[usize],
) -> Result<Tensor> {
    let op = format!(
        "maxpool3d backward{} x {x_shape:?} dy {:?} indices {:?}",
        if pooled.is_some() { " relu" } else { "" },
        dy.shape(),
        indices.shape()
    );
    dy.expect_dtype(&op, "dy", DType::F32)?;
    indices.expect_dtype(&op, "indices", DType::U32)?;
    if x_shape.len() != 5 || x_shape[2..].iter().any(|&s| s < 2) {
        return Err(shape_err(
            &op,
            "x must be [N, C, D, H, W] with every spatial size at least 2",
        ));
    }
    let [n, c, d, h, w] = [0, 1, 2, 3, 4].map(|i| x_shape[i]);
    let out_shape = [n, c, d / 2, h / 2, w / 2];
    if dy.shape() != out_shape
        || indices.shape() != out_shape
        || pooled.is_some_and(|v| v.shape() != out_shape)
    {
        return Err(shape_err(
            &op,
            format!("dy, indices and pooled values must have the pooled shape {out_shape:?}"),
        ));
    }
    if let Some(v) = pooled {
        v.expect_dtype(&op, "pooled", DType::F32)?;
    }
    if numel(x_shape) > u32::MAX as usize {
        return Err(shape_err(&op, "tensor too large for 32-bit indexing"));
    }
    let ctx = dy.ctx();
    let dx = Tensor::empty(ctx, x_shape, DType::F32);
    let (kernel, count) = if w.is_multiple_of(4) {
        // Windows cover everything but a last odd plane or row: zero those.
        if d % 2 == 1 || h % 2 == 1 {
            dx.zero_();
        }
        (
            if pooled.is_some() {
                &POOL_K2_X4_RELU
            } else {
                &POOL_K2_X4
            },
            dy.numel() / 2,
        )
    } else {
        (
            if pooled.is_some() {
                &POOL_K2_RELU
            } else {
                &POOL_K2
            },
            numel(x_shape),
        )
    };
    let u = |v: usize| v as u32;
    let params = MaxPoolParams {
        count: u(count),
        d: u(d),
        h: u(h),
        w: u(w),
        od: u(d / 2),
        oh: u(h / 2),
        ow: u(w / 2),
        _pad: 0,
    };
    ctx.launch(kernel)
        .label(&op)
        .params(&params)
        .bind(&match pooled {
            Some(v) => vec![dy.buffer(), indices.buffer(), dx.buffer(), v.buffer()],
            None => vec![dy.buffer(), indices.buffer(), dx.buffer()],
        })
        .grid(grid_1d((count as u32).div_ceil(WORKGROUP)))?;
    Ok(dx)
}

/// y = relu?(conv3d(x, w, padding) + b), stride 1 (ops::conv3d semantics),
/// on the tape. The backward computes dx only when x needs a gradient, and
/// dw / db only when w or b does.
pub fn conv3d(x: &Var, w: &Var, b: Option<&Var>, padding: usize, relu: bool) -> Result<Var> {
    conv3d_strided(x, w, b, padding, [1, 1, 1], relu)
}

/// `conv3d` with PyTorch's Conv3d stride (`ops::conv3d::conv3d_strided`
/// semantics) on the tape.
pub fn conv3d_strided(
    x: &Var,
    w: &Var,
    b: Option<&Var>,
    padding: usize,
    stride: [usize; 3],
    relu: bool,
) -> Result<Var> {
    let y = conv3d_forward(
        &x.value,
        &w.value,
        b.map(|b| &b.value),
        padding,
        stride,
        relu,
    )?;
    let saved_y = relu.then(|| y.clone());
    let grads = ConvGrads::new(x, w, b, padding, stride);
    let mut inputs = vec![x, w];
    inputs.extend(b);
    Ok(x.tape().record(
        "conv3d",
        &inputs,
        y,
        Box::new(move |dy| {
            let g = match &saved_y {
                Some(y) => relu_mask(dy, y)?,
                None => dy.clone(),
            };
            grads.of(&g)
        }),
    ))
}

/// maxpool3d(relu(conv3d(x, w, b, padding) + b)) (stride 1) as one node on
/// the tape: the same values and gradients as `maxpool3d(conv3d(.., true))`,
/// but the backward folds the ReLU mask into the pool's backward
/// (`maxpool3d_backward_relu`, one pass over the conv output instead of two)
/// and the conv output is not kept for it.
pub fn conv3d_relu_maxpool(x: &Var, w: &Var, b: Option<&Var>, padding: usize) -> Result<Var> {
    let y = conv3d_forward(
        &x.value,
        &w.value,
        b.map(|b| &b.value),
        padding,
        [1, 1, 1],
        true,
    )?;
    let y_shape = y.shape().to_vec();
    let out = maxpool3d_forward(&y)?;
    drop(y);
    let (indices, pooled) = (out.indices, out.values.clone());
    let grads = ConvGrads::new(x, w, b, padding, [1, 1, 1]);
    let mut inputs = vec![x, w];
    inputs.extend(b);
    Ok(x.tape().record(
        "conv3d_relu_maxpool",
        &inputs,
        out.values,
        Box::new(move |dy| grads.of(&maxpool3d_backward_relu(dy, &indices, &pooled, &y_shape)?)),
    ))
}

/// What conv3d's backward keeps: dx only when x needs a gradient, dw / db
/// only when w or b does.
struct ConvGrads {
    padding: usize,
    stride: [usize; 3],
    need_dw: bool,
    need_db: bool,
    has_bias: bool,
    x_shape: Vec<usize>,
    w_shape: Vec<usize>,
    xv: Option<Tensor>,
    wv: Option<Tensor>,
}

impl ConvGrads {
    fn new(x: &Var, w: &Var, b: Option<&Var>, padding: usize, stride: [usize; 3]) -> ConvGrads {
        let need_dw = w.requires_grad();
        let need_db = b.is_some_and(|b| b.requires_grad());
        ConvGrads {
            padding,
            stride,
            need_dw,
            need_db,
            has_bias: b.is_some(),
            x_shape: x.shape().to_vec(),
            w_shape: w.shape().to_vec(),
            xv: (need_dw || need_db).then(|| x.value.clone()),
            wv: x.requires_grad().then(|| w.value.clone()),
        }
    }

    /// [dx, dw, (db)] for the gradient g of the pre-activation output.
    fn of(&self, g: &Tensor) -> Result<Vec<Option<Tensor>>> {
        let (padding, stride) = (self.padding, self.stride);
        let dx = match &self.wv {
            Some(wv) => Some(conv3d_backward_input_strided(
                g,
                wv,
                &self.x_shape,
                padding,
                stride,
            )?),
            None => None,
        };
        let (dw, db) = match &self.xv {
            Some(xv) => {
                let (dw, db) =
                    conv3d_backward_weight_strided(xv, g, &self.w_shape, padding, stride)?;
                (self.need_dw.then_some(dw), self.need_db.then_some(db))
            }
            None => (None, None),
        };
        let mut grads = vec![dx, dw];
        if self.has_bias {
            grads.push(db);
        }
        Ok(grads)
    }
}

/// Max pooling with a 2x2x2 window and stride 2 (ops::maxpool3d semantics)
/// on the tape; the gradient goes to the first maximum of each window.
pub fn maxpool3d(x: &Var) -> Result<Var> {
    Ok(maxpool3d_with_indices(x)?.0)
}

/// `maxpool3d` that also returns the forward's flat argmax indices (u32,
/// the pooled shape), which have no gradient.
pub fn maxpool3d_with_indices(x: &Var) -> Result<(Var, Tensor)> {
    let out = maxpool3d_forward(&x.value)?;
    let indices = out.indices;
    let saved = indices.clone();
    let x_shape = x.shape().to_vec();
    let y = x.tape().record(
        "maxpool3d",
        &[x],
        out.values,
        Box::new(move |dy| Ok(vec![Some(maxpool3d_backward(dy, &saved, &x_shape)?)])),
    );
    Ok((y, indices))
}
