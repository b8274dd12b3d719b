//! Launcher for `kernels/maxpool3d.wgsl`: 3D max pooling with kernel 2 and
//! stride 2 (floor for odd sizes, as PyTorch), returning the maxima and their
//! flat indices within each input volume for the backward.

use std::sync::Arc;

use crate::ops::registry::{Attrs, Inputs, KernelOp};
use crate::ops::BenchCase;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Result, Tensor,
};

const SOURCE: Source = crate::kernel_source!("maxpool3d.wgsl");

crate::params! {
    /// Parameters of the pooling kernels, forward and backward
    /// (`kernels/common/maxpool3d_params.wgsl`).
    pub(crate) struct MaxPoolParams = Params {
        // Invocations: outputs / input elements (k2) or output pairs along x
        // (x4). Then the input and output spatial sizes.
        count: u32,
        d: u32,
        h: u32,
        w: u32,
        od: u32,
        oh: u32,
        ow: u32,
        _pad: u32,
    }
}

const K2: Kernel<MaxPoolParams> = Kernel::new(SOURCE, "maxpool3d_k2");
const K2_X4: Kernel<MaxPoolParams> = Kernel::new(SOURCE, "maxpool3d_k2_x4");
const K2_ROW16: Kernel<MaxPoolParams> = Kernel::new(SOURCE, "maxpool3d_k2_row16");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[K2.info(), K2_X4.info(), K2_ROW16.info()];
const WORKGROUP: u32 = 64;

/// Result of `maxpool3d`: y [N, C, D/2, H/2, W/2] and, for each output, the
/// index z*H*W + y*W + x of its maximum within the (n, c) input volume (u32).
/// On ties the first element in (z, y, x) order is chosen.
pub struct MaxPool3d {
    /// The maxima, [N, C, D/2, H/2, W/2].
    pub values: Tensor,
    /// Where each maximum is (u32), of the values' shape.
    pub indices: Tensor,
}

/// Kernel variants (see the WGSL header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaxPoolVariant {
    /// One invocation per output; any shape.
    General,
    /// Two outputs per invocation from vec4 loads; needs W % 4 == 0.
    X4,
    /// A whole output row per invocation from mat4x4 loads; needs W == 16.
    Row16,
}

/// The max pooling family (`LATENTACT_VARIANT=maxpool3d=general`).
pub const MAXPOOL3D: Family<MaxPoolVariant> = Family::new("maxpool3d");

impl KernelVariant for MaxPoolVariant {
    fn all() -> &'static [MaxPoolVariant] {
        &[
            MaxPoolVariant::X4,
            MaxPoolVariant::General,
            MaxPoolVariant::Row16,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            MaxPoolVariant::General => "general",
            MaxPoolVariant::X4 => "x4",
            MaxPoolVariant::Row16 => "row16",
        }
    }

    /// Every adapter runs them all (their limits are shapes).
    fn is_supported(self, _: &Context) -> bool {
        true
    }
}

/// Max pooling with a 2x2x2 window and stride 2 over x [N, C, D, H, W];
/// every spatial size must be at least 2.
pub fn maxpool3d(x: &Tensor) -> Result<MaxPool3d> {
    maxpool3d_with(x, None)
}

/// `maxpool3d` with a chosen variant (None: Row16 where W == 16 on CPU
/// adapters, else X4 where W % 4 == 0).
pub fn maxpool3d_with(x: &Tensor, variant: Option<MaxPoolVariant>) -> Result<MaxPool3d> {
    let op = format!("maxpool3d x {:?}", x.shape());
    x.expect_dtype(&op, "x", DType::F32)?;
    let s = x.shape();
    if s.len() != 5 {
        return Err(shape_err(&op, "x must be [N, C, D, H, W]"));
    }
    if s[2..].iter().any(|&v| v < 2) {
        return Err(shape_err(
            &op,
            "every spatial size must be at least 2 for a 2x2x2 window",
        ));
    }
    if x.numel() > u32::MAX as usize {
        return Err(shape_err(&op, "tensor too large for 32-bit indexing"));
    }
    let (d, h, w) = (s[2], s[3], s[4]);
    let out_shape = [s[0], s[1], d / 2, h / 2, w / 2];
    let ctx = x.ctx();
    let values = Tensor::empty(ctx, &out_shape, DType::F32);
    let indices = Tensor::empty(ctx, &out_shape, DType::U32);
    if variant == Some(MaxPoolVariant::X4) && w % 4 != 0 {
        return Err(shape_err(&op, "variant X4 needs W % 4 == 0"));
    }
    if variant == Some(MaxPoolVariant::Row16) && w != 16 {
        return Err(shape_err(&op, "variant Row16 needs W == 16"));
    }
    let fits = |v| match v {
        MaxPoolVariant::X4 => w % 4 == 0,
        MaxPoolVariant::Row16 => w == 16,
        MaxPoolVariant::General => true,
    };
    let variant = MAXPOOL3D.choose(ctx, &op, variant, fits, || {
        if w == 16 && ctx.kind == AdapterKind::Cpu {
            MaxPoolVariant::Row16
        } else if w % 4 == 0 {
            MaxPoolVariant::X4
        } else {
            MaxPoolVariant::General
        }
    })?;
    // The X4 variant's invocations each write two outputs, Row16's eight.
    let (kernel, per_invocation) = match variant {
        MaxPoolVariant::General => (&K2, 1),
        MaxPoolVariant::X4 => (&K2_X4, 2),
        MaxPoolVariant::Row16 => (&K2_ROW16, 8),
    };
    let n_out = (values.numel() / per_invocation) as u32;
    let params = MaxPoolParams {
        count: n_out,
        d: d as u32,
        h: h as u32,
        w: w as u32,
        od: out_shape[2] as u32,
        oh: out_shape[3] as u32,
        ow: out_shape[4] as u32,
        _pad: 0,
    };
    ctx.launch(kernel)
        .label(&op)
        .params(&params)
        .bind(&[x.buffer(), values.buffer(), indices.buffer()])
        .grid(grid_1d(n_out.div_ceil(WORKGROUP)))?;
    Ok(MaxPool3d { values, indices })
}

/// `latentact kernel run maxpool3d` (registered in the op table, src/op_table.rs).
pub const MAXPOOL3D_OP: KernelOp = KernelOp {
    name: "maxpool3d",
    about: "y, indices = max_pool3d(x, kernel 2, stride 2) with flat argmax indices (u32) within each input volume; input x [N,C,D,H,W]",
    run: |inp: &Inputs, _attrs: &Attrs| {
        let out = maxpool3d(inp.get("maxpool3d", "x")?)?;
        Ok(vec![
            ("y".into(), out.values),
            ("indices".into(), out.indices),
        ])
    },
};

/// The contact module's first pooling: 480 volumes of 4 channels at 16^3.
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<BenchCase>> {
    let x = Tensor::full(ctx, 1.0, &[480, 4, 16, 16, 16]);
    let mut cases = Vec::new();
    for variant in MAXPOOL3D.bench_variants(ctx) {
        let x = x.clone();
        cases.push(BenchCase {
            name: format!("maxpool3d/{variant:?} 16^3 c4"),
            shape: vec![480, 4, 16, 16, 16],
            flops: None,
            bytes: None,
            run: Box::new(move || maxpool3d_with(&x, Some(variant)).map(|_| ())),
        });
    }
    Ok(cases)
}
