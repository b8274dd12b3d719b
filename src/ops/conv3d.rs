//! Launchers for `kernels/conv3d.wgsl`: 3D convolution with zero padding on
//! all sides, a stride per axis (PyTorch's Conv3d stride; 1 by default),
//! optional bias and fused ReLU, in PyTorch layouts (x `[N, Cin, D, H, W]`,
//! weight `[Cout, Cin, KD, KH, KW]`, bias `[Cout]`). A stride other than 1
//! runs the general variant's `conv3d_strided` entry point; the stride-1
//! fast paths are unchanged.
//!
//! The weight is repacked into vec4 blocks of four output channels first (one
//! small extra dispatch), then each invocation computes 4 outputs along x for
//! 4 output channels (two rows of them in the aligned variant, used when the
//! widths are multiples of 4). The input gradient of a later backward is this
//! same forward with flipped, channel-transposed weights and padding K - 1 - P.

use std::sync::Arc;

use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::ops::BenchCase;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("conv3d.wgsl");
const SOURCE_ALIGNED: Source = crate::kernel_source!("conv3d_aligned.wgsl");
const SOURCE_COLUMN: Source = crate::kernel_source!("conv3d_column.wgsl");
const SOURCE_ROWS8: Source = crate::kernel_source!("conv3d_rows8.wgsl");

crate::params! {
    /// Parameters of the forward kernels (`kernels/common/conv3d_params.wgsl`).
    pub(crate) struct Conv3dParams = Params {
        n: u32,
        cin: u32,
        cout: u32,
        n_cob: u32,
        // Input volume, zero padding on all sides, kernel extent.
        d: u32,
        h: u32,
        w: u32,
        pad: u32,
        kd: u32,
        kh: u32,
        kw: u32,
        // bit 0: add bias, bit 1: ReLU.
        flags: u32,
        // Output volume.
        od: u32,
        oh: u32,
        ow: u32,
        // Number of 4-wide blocks along the output x axis.
        n_xb: u32,
        // Stride per axis (conv3d_strided; 1 for every other entry point).
        sd: u32,
        sh: u32,
        sw: u32,
        _pad: u32,
    }
}

const PACK_WEIGHTS: Kernel<Conv3dParams> = Kernel::new(SOURCE, "pack_weights");
const STRIDED: Kernel<Conv3dParams> = Kernel::new(SOURCE, "conv3d_strided");
const X4C4: Kernel<Conv3dParams> = Kernel::new(SOURCE, "conv3d_x4c4");
const ALIGNED: Kernel<Conv3dParams> = Kernel::new(SOURCE_ALIGNED, "conv3d_aligned");
const COLUMN_C1: Kernel<Conv3dParams> = Kernel::new(SOURCE_COLUMN, "conv3d_column_c1");
const ROWS8: Kernel<Conv3dParams> = Kernel::new(SOURCE_ROWS8, "conv3d_rows8");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    PACK_WEIGHTS.info(),
    STRIDED.info(),
    X4C4.info(),
    ALIGNED.info(),
    COLUMN_C1.info(),
    ROWS8.info(),
];
const WORKGROUP: u32 = 64;
/// Outputs along x, and output channels, per invocation.
const X_BLOCK: usize = 4;
const C_BLOCK: usize = 4;

/// Output spatial size along one axis, (input + 2 padding - kernel) / stride
/// + 1 rounded down, or None when the kernel does not fit.
fn out_size(input: usize, kernel: usize, padding: usize, stride: usize) -> Option<usize> {
    (input + 2 * padding)
        .checked_sub(kernel)
        .map(|span| span / stride + 1)
}

/// The output shape [N, Cout, OD, OH, OW] (stride 1), or an error naming the shapes.
pub fn conv3d_out_shape(
    x_shape: &[usize],
    w_shape: &[usize],
    padding: usize,
) -> Result<[usize; 5]> {
    conv3d_out_shape_strided(x_shape, w_shape, padding, [1, 1, 1])
}

/// The output shape [N, Cout, OD, OH, OW] with a stride (sd, sh, sw), or an
/// error naming the shapes.
pub fn conv3d_out_shape_strided(
    x_shape: &[usize],
    w_shape: &[usize],
    padding: usize,
    stride: [usize; 3],
) -> Result<[usize; 5]> {
    let op = format!("conv3d x {x_shape:?} weight {w_shape:?} padding {padding} stride {stride:?}");
    if stride.contains(&0) {
        return Err(shape_err(&op, "stride must be positive on every axis"));
    }
    if x_shape.len() != 5 {
        return Err(shape_err(&op, "x must be [N, Cin, D, H, W]"));
    }
    if w_shape.len() != 5 {
        return Err(shape_err(&op, "weight must be [Cout, Cin, KD, KH, KW]"));
    }
    if x_shape[1] != w_shape[1] {
        return Err(shape_err(
            &op,
            format!(
                "x has {} input channels but weight expects {}",
                x_shape[1], w_shape[1]
            ),
        ));
    }
    if w_shape.contains(&0) {
        return Err(shape_err(&op, "weight has an empty axis"));
    }
    let mut out = [x_shape[0], w_shape[0], 0, 0, 0];
    for a in 0..3 {
        out[2 + a] =
            out_size(x_shape[2 + a], w_shape[2 + a], padding, stride[a]).ok_or_else(|| {
                shape_err(
                    &op,
                    format!(
                        "kernel size {} does not fit input size {} with padding {padding}",
                        w_shape[2 + a],
                        x_shape[2 + a]
                    ),
                )
            })?;
    }
    Ok(out)
}

/// Kernel variants (see the headers of the WGSL files).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Conv3dVariant {
    /// `conv3d.wgsl`: any shape.
    General,
    /// `conv3d_aligned.wgsl`: input and output widths multiples of 4,
    /// kernel width at most `MAX_ALIGNED_KW`.
    Aligned,
    /// `conv3d_column.wgsl`: one input channel, a 3x3x3 kernel, input
    /// and output widths multiples of 4; the default for those on CPU
    /// adapters (the heatmap branch's first layer).
    ColumnC1,
    /// `conv3d_rows8.wgsl`: 3x3x3 kernel, padding 1, input and output 8
    /// wide; the default for those on CPU adapters (the 8^3 layer).
    Rows8,
}

/// The widest kernel the aligned variant's four-chunk window holds.
pub const MAX_ALIGNED_KW: usize = 10;

/// The conv3d forward's family (`LATENTACT_VARIANT=conv3d=aligned`).
pub const CONV3D: Family<Conv3dVariant> = Family::new("conv3d");

impl KernelVariant for Conv3dVariant {
    fn all() -> &'static [Conv3dVariant] {
        &[
            Conv3dVariant::Aligned,
            Conv3dVariant::General,
            Conv3dVariant::ColumnC1,
            Conv3dVariant::Rows8,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            Conv3dVariant::General => "general",
            Conv3dVariant::Aligned => "aligned",
            Conv3dVariant::ColumnC1 => "column",
            Conv3dVariant::Rows8 => "rows8",
        }
    }

    /// Every adapter runs them all (their limits are shapes: `supports`).
    fn is_supported(self, _: &Context) -> bool {
        true
    }
}

impl Conv3dVariant {
    /// Whether this variant handles input x [N, Cin, D, H, W], weight
    /// [Cout, Cin, KD, KH, KW] and output width `ow`.
    pub fn supports(self, x_shape: &[usize], w_shape: &[usize], ow: usize) -> bool {
        let (w, kw) = (x_shape[4], w_shape[4]);
        match self {
            Conv3dVariant::General => true,
            Conv3dVariant::Aligned => {
                w.is_multiple_of(4) && ow.is_multiple_of(4) && kw <= MAX_ALIGNED_KW
            }
            Conv3dVariant::ColumnC1 => {
                w.is_multiple_of(4)
                    && ow.is_multiple_of(4)
                    && x_shape[1] == 1
                    && w_shape[2..] == [3, 3, 3]
            }
            // Width 8 in and out with a 3-wide kernel means padding 1.
            Conv3dVariant::Rows8 => w == 8 && ow == 8 && w_shape[2..] == [3, 3, 3],
        }
    }

    /// What `supports` needs, for error messages.
    fn needs(self) -> String {
        match self {
            Conv3dVariant::General => String::new(),
            Conv3dVariant::Aligned => {
                format!("widths multiple of 4 and kernel width <= {MAX_ALIGNED_KW}")
            }
            Conv3dVariant::ColumnC1 => {
                "one input channel, a 3x3x3 kernel and widths multiple of 4".into()
            }
            Conv3dVariant::Rows8 => "a 3x3x3 kernel, padding 1 and widths 8".into(),
        }
    }
}

/// y = relu?(conv3d(x, weight, padding) + bias). Stride 1, zero padding
/// `padding` on every side of each spatial axis; any kernel size and channel
/// counts. Uses the aligned variant where it applies.
pub fn conv3d(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    padding: usize,
    relu: bool,
) -> Result<Tensor> {
    conv3d_with(x, weight, bias, padding, relu, None)
}

/// `conv3d` with a chosen variant (None: the best that applies). Asking for a
/// variant that does not support the shape is an error.
pub fn conv3d_with(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    padding: usize,
    relu: bool,
    variant: Option<Conv3dVariant>,
) -> Result<Tensor> {
    conv3d_strided_with(x, weight, bias, padding, [1, 1, 1], relu, variant)
}

/// `conv3d` with PyTorch's Conv3d stride (sd, sh, sw): output z reads input
/// z * sd + kz - padding, and each output size is (input + 2 padding -
/// kernel) / stride + 1, rounded down.
pub fn conv3d_strided(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    padding: usize,
    stride: [usize; 3],
    relu: bool,
) -> Result<Tensor> {
    conv3d_strided_with(x, weight, bias, padding, stride, relu, None)
}

/// `conv3d_strided` with a chosen variant (None: the best that applies; a
/// stride other than 1 needs `General`, the only variant with a strided
/// entry point). Asking for a variant that does not support the shape is an
/// error.
pub fn conv3d_strided_with(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    padding: usize,
    stride: [usize; 3],
    relu: bool,
    variant: Option<Conv3dVariant>,
) -> Result<Tensor> {
    let out_shape = conv3d_out_shape_strided(x.shape(), weight.shape(), padding, stride)?;
    let strided = stride != [1, 1, 1];
    let op = format!(
        "conv3d x {:?} weight {:?} padding {padding}{}",
        x.shape(),
        weight.shape(),
        if strided {
            format!(" stride {stride:?}")
        } else {
            String::new()
        }
    );
    x.expect_dtype(&op, "x", DType::F32)?;
    weight.expect_dtype(&op, "weight", DType::F32)?;
    if let Some(b) = bias {
        b.expect_dtype(&op, "bias", DType::F32)?;
        if b.shape() != [weight.shape()[0]] {
            return Err(shape_err(
                &op,
                format!(
                    "bias {:?} must be [Cout] = [{}]",
                    b.shape(),
                    weight.shape()[0]
                ),
            ));
        }
    }
    let ctx = x.ctx();
    let [n, cin, d, h, w] = [0, 1, 2, 3, 4].map(|i| x.shape()[i]);
    let [cout, _, kd, kh, kw] = [0, 1, 2, 3, 4].map(|i| weight.shape()[i]);
    let [_, _, od, oh, ow] = out_shape;
    match variant {
        Some(v) if strided && v != Conv3dVariant::General => {
            return Err(shape_err(
                &op,
                format!("variant {v:?} needs stride 1 (only General has a strided kernel)"),
            ))
        }
        Some(v) if !v.supports(x.shape(), weight.shape(), ow) => {
            return Err(shape_err(&op, format!("variant {v:?} needs {}", v.needs())))
        }
        _ => {}
    }
    let fits = |v: Conv3dVariant| {
        if strided {
            v == Conv3dVariant::General
        } else {
            v.supports(x.shape(), weight.shape(), ow)
        }
    };
    let variant = CONV3D.choose(ctx, &op, variant, fits, || {
        if strided {
            Conv3dVariant::General
        } else if ctx.kind == AdapterKind::Cpu && fits(Conv3dVariant::ColumnC1) {
            Conv3dVariant::ColumnC1
        } else if ctx.kind == AdapterKind::Cpu && fits(Conv3dVariant::Rows8) {
            Conv3dVariant::Rows8
        } else if fits(Conv3dVariant::Aligned) {
            Conv3dVariant::Aligned
        } else {
            Conv3dVariant::General
        }
    })?;
    let n_cob = cout.div_ceil(C_BLOCK);
    let n_xb = ow.div_ceil(X_BLOCK);
    let y = Tensor::empty(ctx, &out_shape, DType::F32);
    if y.numel() == 0 {
        return Ok(y);
    }
    let too_big = |v: usize| v > u32::MAX as usize;
    if too_big(x.numel()) || too_big(y.numel()) || too_big(n * od * oh * n_xb) {
        return Err(shape_err(&op, "tensor too large for 32-bit indexing"));
    }
    if n_cob > ctx.limits.max_compute_workgroups_per_dimension as usize {
        return Err(shape_err(
            &op,
            format!("{cout} output channels is too many"),
        ));
    }
    let flags = bias.is_some() as usize | (relu as usize) << 1;
    let [sd, sh, sw] = stride;
    let u = |v: usize| v as u32;
    let params = Conv3dParams {
        n: u(n),
        cin: u(cin),
        cout: u(cout),
        n_cob: u(n_cob),
        d: u(d),
        h: u(h),
        w: u(w),
        pad: u(padding),
        kd: u(kd),
        kh: u(kh),
        kw: u(kw),
        flags: u(flags),
        od: u(od),
        oh: u(oh),
        ow: u(ow),
        n_xb: u(n_xb),
        sd: u(sd),
        sh: u(sh),
        sw: u(sw),
        _pad: 0,
    };

    let packed_len = n_cob * cin * kd * kh * kw;
    let packed = Tensor::empty(ctx, &[packed_len, 4], DType::F32);
    ctx.launch(&PACK_WEIGHTS)
        .label(&format!("{op} (pack weights)"))
        .params(&params)
        .bind(&[weight.buffer(), packed.buffer()])
        .grid([(packed_len as u32).div_ceil(WORKGROUP), 1, 1])?;
    let bias_buf = bias.map_or(packed.buffer(), |b| b.buffer());
    // The aligned variant computes two output rows per invocation, the
    // column variant all of them, rows8 two whole rows.
    let rows_per_invocation = match variant {
        Conv3dVariant::General => 1,
        Conv3dVariant::Aligned | Conv3dVariant::Rows8 => 2,
        Conv3dVariant::ColumnC1 => oh,
    };
    let x_blocks = if variant == Conv3dVariant::Rows8 {
        1
    } else {
        n_xb
    };
    let blocks = (n * od * oh.div_ceil(rows_per_invocation) * x_blocks) as u32;
    let [gx, gy, _] = grid_1d(blocks.div_ceil(WORKGROUP));
    // Channel blocks per invocation of the aligned kernel: its v2 takes two
    // (docs/performance.md change 5: 960 x 8^3, 4 -> 8 about 10% faster on
    // llvmpipe; not measured on a GPU).
    let cb = if matches!(variant, Conv3dVariant::Aligned | Conv3dVariant::Rows8) && n_cob > 1 {
        2
    } else {
        1
    };
    let aligned = [
        ("KW", kw as f64),
        ("PAD", padding as f64),
        ("CB", cb as f64),
    ];
    let column = [("PAD", padding as f64)];
    let (kernel, constants): (_, &[(&str, f64)]) = match variant {
        Conv3dVariant::General if strided => (&STRIDED, &[]),
        Conv3dVariant::General => (&X4C4, &[]),
        Conv3dVariant::Aligned => (&ALIGNED, &aligned),
        Conv3dVariant::ColumnC1 => (&COLUMN_C1, &column),
        Conv3dVariant::Rows8 => (&ROWS8, &aligned[2..]),
    };
    ctx.launch(kernel)
        .label(&op)
        .constants(constants)
        .params(&params)
        .bind(&[x.buffer(), packed.buffer(), bias_buf, y.buffer()])
        .grid([gx, gy, n_cob.div_ceil(cb) as u32])?;
    Ok(y)
}

/// The input gradient of a 3x3x3, padding 1, stride 1 convolution of
/// width-8 volumes as `conv3d_rows8` with the kernel flipped (`FLIP`): dy
/// [N, Cout, D, H, 8] and the weights packed transposed (`packed_t`, as
/// conv3d_backward_dx.wgsl's pack_weights_t writes them: vec4s over 4 input
/// channels, [ceil(Cin / 4), Cout, 27]) give dx [N, Cin, D, H, 8].
pub(crate) fn rows8_input_grad(
    op: &str,
    dy: &Tensor,
    packed_t: &Tensor,
    dx: &Tensor,
) -> Result<()> {
    let [n, cout, d, h, w] = [0, 1, 2, 3, 4].map(|i| dy.shape()[i]);
    let cin = dx.shape()[1];
    let n_cib = cin.div_ceil(C_BLOCK);
    let u = |v: usize| v as u32;
    // The forward's roles swapped: dy's channels in, dx's out.
    let params = Conv3dParams {
        n: u(n),
        cin: u(cout),
        cout: u(cin),
        n_cob: u(n_cib),
        d: u(d),
        h: u(h),
        w: u(w),
        pad: 1,
        kd: 3,
        kh: 3,
        kw: 3,
        flags: 0,
        od: u(d),
        oh: u(h),
        ow: u(w),
        n_xb: u(w.div_ceil(X_BLOCK)),
        sd: 1,
        sh: 1,
        sw: 1,
        _pad: 0,
    };
    let cb = if n_cib > 1 { 2 } else { 1 };
    let blocks = (n * d * h.div_ceil(2)) as u32;
    let [gx, gy, _] = grid_1d(blocks.div_ceil(WORKGROUP));
    // Binding 3 (the bias) is unread: flags 0.
    dy.ctx()
        .launch(&ROWS8)
        .label(op)
        .constants(&[("CB", cb as f64), ("FLIP", 1.0)])
        .params(&params)
        .bind(&[
            dy.buffer(),
            packed_t.buffer(),
            packed_t.buffer(),
            dx.buffer(),
        ])
        .grid([gx, gy, n_cib.div_ceil(cb) as u32])
}

/// `latentact kernel run conv3d` (registered in the op table, src/op_table.rs).
pub const CONV3D_OP: KernelOp = KernelOp {
    name: "conv3d",
    about: "y = relu?(conv3d(x, weight) + bias) (PyTorch's Conv3d with zero padding); inputs x [N,Cin,D,H,W], weight [Cout,Cin,KD,KH,KW], optional bias [Cout]; attrs padding=P (0), stride=S or SD,SH,SW (1), relu=true|false",
    run: |inp: &Inputs, attrs: &Attrs| {
        let padding = attrs.u32_or("padding", 0)? as usize;
        let stride = stride_attr(attrs)?;
        let relu = attrs.bool("relu")?;
        let y = conv3d_strided(
            inp.get("conv3d", "x")?,
            inp.get("conv3d", "weight")?,
            inp.opt("bias"),
            padding,
            stride,
            relu,
        )?;
        Ok(vec![("y".into(), y)])
    },
};

/// The `stride` attribute of a `kernel run` conv3d: one value for every
/// axis, or three (depth, height, width), as PyTorch's int or tuple; each
/// positive. Default 1.
pub fn stride_attr(attrs: &Attrs) -> Result<[usize; 3]> {
    let stride = match attrs.usize_list("stride")? {
        None => [1, 1, 1],
        Some(v) if v.len() == 1 => [v[0]; 3],
        Some(v) if v.len() == 3 => [v[0], v[1], v[2]],
        Some(v) => {
            return Err(shape_err(
                "conv3d",
                format!("stride={v:?} must be one value or three (depth, height, width)"),
            ))
        }
    };
    if stride.contains(&0) {
        return Err(shape_err(
            "conv3d",
            format!("stride={stride:?} must be positive on every axis"),
        ));
    }
    Ok(stride)
}

/// The contact module's five layers (SPEC §4) at the small-preset InterCode
/// step's 960 volumes (batch 32 x T 30), kernel 3, padding 1, ReLU: 16^3 1->4,
/// 8^3 4->8, 4^3 8->8, 2^3 8->16, 1^3 16->16: the forward of every variant
/// that applies, and the backward pieces (ReLU mask, dw + db, dx; dx not for
/// the first layer, whose input is a heatmap without gradient). (Branch 2's
/// first layer, 3->4 at 16^3, runs on one volume.)
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    use crate::autograd::conv3d::{
        conv3d_backward_input_with, conv3d_backward_weight_with, relu_mask, CONV3D_BACKWARD_DW,
        CONV3D_BACKWARD_DX,
    };
    let n = 960;
    let layers: [(usize, usize, usize); 5] =
        [(16, 1, 4), (8, 4, 8), (4, 8, 8), (2, 8, 16), (1, 16, 16)];
    let mut cases = Vec::new();
    for (s, cin, cout) in layers {
        let x = Tensor::full(ctx, 0.5, &[n, cin, s, s, s]);
        let w = Tensor::full(ctx, 0.1, &[cout, cin, 3, 3, 3]);
        let b = Tensor::full(ctx, 0.0, &[cout]);
        let dy = Tensor::full(ctx, 0.25, &[n, cout, s, s, s]);
        let flops = 2.0 * (n * cout * s * s * s * cin * 27) as f64;
        let shape = vec![n, cin, s, s, s, cout];
        for variant in CONV3D.bench_variants(ctx) {
            if !variant.supports(&[n, cin, s, s, s], &[cout, cin, 3, 3, 3], s) {
                continue;
            }
            let (x, w, b) = (x.clone(), w.clone(), b.clone());
            cases.push(BenchCase {
                name: format!("conv3d/{variant:?} {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops),
                bytes: None,
                run: Box::new(move || {
                    conv3d_with(&x, &w, Some(&b), 1, true, Some(variant)).map(|_| ())
                }),
            });
        }
        if s >= 4 {
            // A stride-2 layer of the same size (conv3d_strided, dx_strided,
            // dw_general with the stride).
            let os = (s + 2 - 3) / 2 + 1;
            let (x, w, b) = (x.clone(), w.clone(), b.clone());
            let (x2, w2) = (x.clone(), w.clone());
            let dy2 = Tensor::full(ctx, 0.25, &[n, cout, os, os, os]);
            let dy3 = dy2.clone();
            let flops2 = 2.0 * (n * cout * os * os * os * cin * 27) as f64;
            cases.push(BenchCase {
                name: format!("conv3d/strided2 {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops2),
                bytes: None,
                run: Box::new(move || {
                    conv3d_strided(&x, &w, Some(&b), 1, [2, 2, 2], true).map(|_| ())
                }),
            });
            let xs = [n, cin, s, s, s];
            cases.push(BenchCase {
                name: format!("conv3d_backward/dx strided2 {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops2),
                bytes: None,
                run: Box::new(move || {
                    crate::autograd::conv3d::conv3d_backward_input_strided(
                        &dy2,
                        &w2,
                        &xs,
                        1,
                        [2, 2, 2],
                    )
                    .map(|_| ())
                }),
            });
            cases.push(BenchCase {
                name: format!("conv3d_backward/dw strided2 {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops2),
                bytes: None,
                run: Box::new(move || {
                    crate::autograd::conv3d::conv3d_backward_weight_strided(
                        &x2,
                        &dy3,
                        &[cout, cin, 3, 3, 3],
                        1,
                        [2, 2, 2],
                    )
                    .map(|_| ())
                }),
            });
        }
        let (y, g) = (dy.clone(), dy.clone());
        cases.push(BenchCase {
            name: format!("conv3d_backward/relu_mask {s}^3 {cin}->{cout}"),
            shape: shape.clone(),
            flops: None,
            bytes: None,
            run: Box::new(move || relu_mask(&g, &y).map(|_| ())),
        });
        for variant in CONV3D_BACKWARD_DW.bench_variants(ctx) {
            if !variant.supports(s, s, 3, 3) {
                continue;
            }
            let (x, dy) = (x.clone(), dy.clone());
            cases.push(BenchCase {
                name: format!("conv3d_backward/dw {variant:?} {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops),
                bytes: None,
                run: Box::new(move || {
                    conv3d_backward_weight_with(&x, &dy, &[cout, cin, 3, 3, 3], 1, Some(variant))
                        .map(|_| ())
                }),
            });
        }
        if cin == 1 {
            continue;
        }
        for variant in CONV3D_BACKWARD_DX.bench_variants(ctx) {
            if !variant.supports(s, s, [3, 3, 3], 1) {
                continue;
            }
            let (w, dy) = (w.clone(), dy.clone());
            let x_shape = [n, cin, s, s, s];
            cases.push(BenchCase {
                name: format!("conv3d_backward/dx {variant:?} {s}^3 {cin}->{cout}"),
                shape: shape.clone(),
                flops: Some(flops),
                bytes: None,
                run: Box::new(move || {
                    conv3d_backward_input_with(&dy, &w, &x_shape, 1, Some(variant)).map(|_| ())
                }),
            });
        }
    }
    Ok(cases)
}
