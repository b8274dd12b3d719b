//! Launchers for `kernels/elementwise.wgsl`: unary ops and broadcasting binary ops.

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{vec4_or, widest, Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, numel, shape_err, Context, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("elementwise.wgsl");
const MAX_RANK: usize = 8;

crate::params! {
    /// Parameters of every entry point of `kernels/elementwise.wgsl`.
    pub(crate) struct ElementwiseParams = Params {
        n: u32,
        rank: u32,
        op: u32,
        alpha: f32,
        // Output shape and the element strides of a and b (0 on broadcast
        // axes), innermost axis last, padded to 8 axes.
        shape: [u32; 8],
        a_strides: [u32; 8],
        b_strides: [u32; 8],
    }
}

const UNARY: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "unary");
const BINARY: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "binary");
const BINARY_SUFFIX: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "binary_suffix");
const UNARY4: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "unary4");
const BINARY_SUFFIX4: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "binary_suffix4");
const UNARY_BACKWARD4: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "unary_backward4");
const BINARY_SUFFIX16: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "binary_suffix16");
const UNARY_BACKWARD: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "unary_backward");
const SUM_TO_SHAPE: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "sum_to_shape");
const SUM_ROWS: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "sum_rows");
const SUM_ROWS4: Kernel<ElementwiseParams> = Kernel::new(SOURCE, "sum_rows4");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    UNARY.info(),
    BINARY.info(),
    BINARY_SUFFIX.info(),
    UNARY4.info(),
    BINARY_SUFFIX4.info(),
    UNARY_BACKWARD4.info(),
    BINARY_SUFFIX16.info(),
    UNARY_BACKWARD.info(),
    SUM_TO_SHAPE.info(),
    SUM_ROWS.info(),
    SUM_ROWS4.info(),
];

/// A one-operand elementwise function.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    /// −x.
    Neg,
    /// eˣ.
    Exp,
    /// ln x.
    Log,
    /// √x.
    Sqrt,
    /// 1 / √x.
    Rsqrt,
    /// |x|.
    Abs,
    /// max(x, 0).
    Relu,
    /// 1 / (1 + e^−x).
    Sigmoid,
    /// tanh x.
    Tanh,
    /// tanh approximation, as PyTorch's `gelu(approximate="tanh")`.
    Gelu,
    /// Exact GELU, x Φ(x) = ½ x (1 + erf(x/√2)), as PyTorch's
    /// `gelu(approximate="none")` (its default).
    GeluErf,
    /// x · sigmoid(x).
    Silu,
    /// log(1 + eˣ), and x above 20, as PyTorch's `softplus` (beta 1,
    /// threshold 20).
    Softplus,
    /// x².
    Square,
    /// 1 / x.
    Recip,
    /// x + c.
    AddScalar(f32),
    /// x · c.
    MulScalar(f32),
    /// xᶜ.
    PowScalar(f32),
    /// max(x, c).
    ClampMin(f32),
    /// min(x, c).
    ClampMax(f32),
    /// 1.0 where x > threshold, else 0.0.
    GreaterThan(f32),
}

impl Unary {
    fn code(self) -> (u32, f32) {
        use Unary::*;
        match self {
            Neg => (0, 0.0),
            Exp => (1, 0.0),
            Log => (2, 0.0),
            Sqrt => (3, 0.0),
            Rsqrt => (4, 0.0),
            Abs => (5, 0.0),
            Relu => (6, 0.0),
            Sigmoid => (7, 0.0),
            Tanh => (8, 0.0),
            Gelu => (9, 0.0),
            GeluErf => (19, 0.0),
            Silu => (10, 0.0),
            Softplus => (20, 0.0),
            Square => (11, 0.0),
            Recip => (12, 0.0),
            AddScalar(a) => (13, a),
            MulScalar(a) => (14, a),
            PowScalar(a) => (15, a),
            ClampMin(a) => (16, a),
            ClampMax(a) => (17, a),
            GreaterThan(a) => (18, a),
        }
    }

    /// Parses "relu", "add_scalar:0.5", ... (the `kernel run` spelling).
    pub fn parse(s: &str) -> Option<Unary> {
        use Unary::*;
        let (name, arg) = match s.split_once(':') {
            Some((n, a)) => (n, a.parse::<f32>().ok()),
            None => (s, None),
        };
        Some(match (name, arg) {
            ("neg", _) => Neg,
            ("exp", _) => Exp,
            ("log", _) => Log,
            ("sqrt", _) => Sqrt,
            ("rsqrt", _) => Rsqrt,
            ("abs", _) => Abs,
            ("relu", _) => Relu,
            ("sigmoid", _) => Sigmoid,
            ("tanh", _) => Tanh,
            ("gelu" | "gelu_tanh", _) => Gelu,
            ("gelu_erf", _) => GeluErf,
            ("silu", _) => Silu,
            ("softplus", _) => Softplus,
            ("square", _) => Square,
            ("recip", _) => Recip,
            ("add_scalar", Some(a)) => AddScalar(a),
            ("mul_scalar", Some(a)) => MulScalar(a),
            ("pow_scalar", Some(a)) => PowScalar(a),
            ("clamp_min", Some(a)) => ClampMin(a),
            ("clamp_max", Some(a)) => ClampMax(a),
            ("gt", Some(a)) => GreaterThan(a),
            _ => return None,
        })
    }
}

/// A two-operand elementwise function, with broadcasting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    /// a + b.
    Add,
    /// a − b.
    Sub,
    /// a · b.
    Mul,
    /// a / b.
    Div,
    /// max(a, b).
    Max,
    /// min(a, b).
    Min,
    /// aᵇ.
    Pow,
    /// 1.0 where a > b, else 0.0.
    Greater,
}

impl Binary {
    fn code(self) -> u32 {
        self as u32
    }
    /// The op of a `kernel run` name (`add`, `sub`, ...).
    pub fn parse(s: &str) -> Option<Binary> {
        use Binary::*;
        Some(match s {
            "add" => Add,
            "sub" => Sub,
            "mul" => Mul,
            "div" => Div,
            "max" => Max,
            "min" => Min,
            "pow" => Pow,
            "gt" => Greater,
            _ => return None,
        })
    }
}

/// Records one dispatch of an elementwise entry point over `n` elements.
fn launch(
    ctx: &Context,
    label: &str,
    kernel: &Kernel<ElementwiseParams>,
    params: &ElementwiseParams,
    buffers: &[&wgpu::Buffer],
) -> Result<()> {
    ctx.launch(kernel)
        .label(label)
        .params(params)
        .bind(buffers)
        .grid(grid_1d(params.n.div_ceil(256)))
}

/// The first `dims.len()` entries of an 8-axis parameter array, the rest `fill`.
fn axes(dims: impl IntoIterator<Item = u32>, fill: u32) -> [u32; MAX_RANK] {
    let mut out = [fill; MAX_RANK];
    for (o, d) in out.iter_mut().zip(dims) {
        *o = d;
    }
    out
}

/// `op` applied to every element of x.
pub fn unary(x: &Tensor, op: Unary) -> Result<Tensor> {
    x.expect_dtype("unary", "x", DType::F32)?;
    let ctx = x.ctx();
    let out = Tensor::empty(ctx, x.shape(), DType::F32);
    let (code, alpha) = op.code();
    let (kernel, w) = vec4_or(&[x.numel()], &UNARY4, &UNARY);
    let params = ElementwiseParams {
        n: (x.numel() / w) as u32,
        op: code,
        alpha,
        ..Default::default()
    };
    launch(
        ctx,
        &format!("unary {op:?} {:?}", x.shape()),
        kernel,
        &params,
        &[x.buffer(), out.buffer()],
    )?;
    Ok(out)
}

/// NumPy broadcasting: shapes are aligned at the innermost axis and each axis
/// must match or be 1.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let rank = a.len().max(b.len());
    let mut out = vec![0; rank];
    for i in 0..rank {
        let da = if i + a.len() >= rank {
            a[i + a.len() - rank]
        } else {
            1
        };
        let db = if i + b.len() >= rank {
            b[i + b.len() - rank]
        } else {
            1
        };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return None,
        };
    }
    Some(out)
}

/// True when `shape`, without its leading 1s, equals the trailing axes of
/// `out`: then element i of the output reads element i mod len of the operand.
fn is_suffix(shape: &[usize], out: &[usize]) -> bool {
    let lead = shape.iter().take_while(|&&d| d == 1).count();
    let core = &shape[lead..];
    core.len() <= out.len() && out[out.len() - core.len()..] == *core && numel(shape) > 0
}

/// Element strides of `shape` seen through the broadcast `out` shape.
fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<u32> {
    let rank = out.len();
    let mut strides = vec![0u32; rank];
    let mut s = 1usize;
    for i in (0..shape.len()).rev() {
        let o = i + rank - shape.len();
        strides[o] = if shape[i] == 1 { 0 } else { s as u32 };
        s *= shape[i];
    }
    strides
}

/// `op` of a and b broadcast to a common shape (NumPy rules).
pub fn binary(a: &Tensor, b: &Tensor, op: Binary) -> Result<Tensor> {
    let name = format!("binary {op:?} {:?} {:?}", a.shape(), b.shape());
    a.expect_dtype(&name, "a", DType::F32)?;
    b.expect_dtype(&name, "b", DType::F32)?;
    let shape = broadcast_shape(a.shape(), b.shape())
        .ok_or_else(|| shape_err(&name, "shapes do not broadcast"))?;
    if shape.len() > MAX_RANK {
        return Err(shape_err(
            &name,
            format!("rank {} exceeds the kernel's {MAX_RANK}", shape.len()),
        ));
    }
    let ctx = a.ctx();
    let out = Tensor::empty(ctx, &shape, DType::F32);
    let n = out.numel() as u32;
    if is_suffix(a.shape(), &shape) && is_suffix(b.shape(), &shape) {
        // The suffix kernels read the operands' lengths from shape[0..2], in
        // vec4s where every length is a multiple of 4.
        let (na, nb) = (a.numel(), b.numel());
        let (kernel, w) = widest(
            &[n as usize, na, nb],
            &BINARY_SUFFIX16,
            &BINARY_SUFFIX4,
            &BINARY_SUFFIX,
        );
        let params = ElementwiseParams {
            n: n / w as u32,
            rank: shape.len() as u32,
            op: op.code(),
            shape: axes([(na / w) as u32, (nb / w) as u32], 0),
            ..Default::default()
        };
        launch(
            ctx,
            &name,
            kernel,
            &params,
            &[a.buffer(), out.buffer(), b.buffer()],
        )?;
        return Ok(out);
    }
    let params = ElementwiseParams {
        n,
        rank: shape.len() as u32,
        op: op.code(),
        alpha: 0.0,
        shape: axes(shape.iter().map(|&d| d as u32), 1),
        a_strides: axes(broadcast_strides(a.shape(), &shape), 1),
        b_strides: axes(broadcast_strides(b.shape(), &shape), 1),
    };
    launch(
        ctx,
        &name,
        &BINARY,
        &params,
        &[a.buffer(), out.buffer(), b.buffer()],
    )?;
    Ok(out)
}

/// Gradient of `unary`: gx = gy * f'(x), given x and the forward output y.
pub fn unary_backward(x: &Tensor, y: &Tensor, gy: &Tensor, op: Unary) -> Result<Tensor> {
    let name = format!("unary_backward {op:?} {:?}", x.shape());
    if y.shape() != x.shape() || gy.shape() != x.shape() {
        return Err(shape_err(
            &name,
            format!(
                "x {:?}, y {:?} and gy {:?} must match",
                x.shape(),
                y.shape(),
                gy.shape()
            ),
        ));
    }
    let ctx = x.ctx();
    let out = Tensor::empty(ctx, x.shape(), DType::F32);
    let (code, alpha) = op.code();
    let (kernel, w) = vec4_or(&[x.numel()], &UNARY_BACKWARD4, &UNARY_BACKWARD);
    let params = ElementwiseParams {
        n: (x.numel() / w) as u32,
        op: code,
        alpha,
        ..Default::default()
    };
    launch(
        ctx,
        &name,
        kernel,
        &params,
        &[x.buffer(), out.buffer(), gy.buffer(), y.buffer()],
    )?;
    Ok(out)
}

/// Sums a gradient of a broadcast shape back to the operand's `shape`
/// (the backward of broadcasting). Returns `g` itself when nothing broadcast.
pub fn sum_to_shape(g: &Tensor, shape: &[usize]) -> Result<Tensor> {
    if g.shape() == shape {
        return Ok(g.clone());
    }
    let name = format!("sum_to_shape {:?} -> {:?}", g.shape(), shape);
    let full = g.shape();
    if broadcast_shape(shape, full).as_deref() != Some(full) || shape.len() > full.len() {
        return Err(shape_err(
            &name,
            "target shape does not broadcast to the gradient's shape",
        ));
    }
    if full.len() > MAX_RANK {
        return Err(shape_err(
            &name,
            format!("rank {} exceeds the kernel's {MAX_RANK}", full.len()),
        ));
    }
    let rank = full.len();
    let mut padded = vec![1usize; rank - shape.len()];
    padded.extend_from_slice(shape);
    let mut g_strides = vec![0u32; rank];
    let mut s = 1usize;
    for d in (0..rank).rev() {
        g_strides[d] = s as u32;
        s *= full[d];
    }
    let reduced: Vec<u32> = (0..rank)
        .map(|d| if padded[d] == 1 { full[d] as u32 } else { 1 })
        .collect();
    let ctx = g.ctx();
    let out = Tensor::empty(ctx, shape, DType::F32);
    // Broadcast along leading axes only: a column sum of g as [rows, n].
    let kept = padded.iter().position(|&d| d != 1).unwrap_or(rank);
    if padded[kept..] == full[kept..] {
        let rows: usize = full[..kept].iter().product();
        let n: usize = full[kept..].iter().product();
        let (kernel, w) = vec4_or(&[n], &SUM_ROWS4, &SUM_ROWS);
        let params = ElementwiseParams {
            n: n as u32,
            rank: 2,
            op: 0,
            alpha: 0.0,
            shape: axes([rows as u32, n as u32], 1),
            a_strides: axes([n as u32, 1], 0),
            b_strides: axes([], 1),
        };
        ctx.launch(kernel)
            .label(&name)
            .params(&params)
            .bind(&[g.buffer(), out.buffer()])
            .grid(grid_1d((n / w).div_ceil(8) as u32))?;
        return Ok(out);
    }
    // shape: the target shape, a_strides: g's strides, b_strides: the
    // extent summed over per axis.
    let params = ElementwiseParams {
        n: out.numel() as u32,
        rank: rank as u32,
        op: 0,
        alpha: 0.0,
        shape: axes(padded.iter().map(|&d| d as u32), 1),
        a_strides: axes(g_strides, 1),
        b_strides: axes(reduced, 1),
    };
    launch(
        ctx,
        &name,
        &SUM_TO_SHAPE,
        &params,
        &[g.buffer(), out.buffer()],
    )?;
    Ok(out)
}

/// a + b, broadcast.
pub fn add(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, Binary::Add)
}
/// a − b, broadcast.
pub fn sub(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, Binary::Sub)
}
/// a · b, broadcast.
pub fn mul(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, Binary::Mul)
}
/// a / b, broadcast.
pub fn div(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    binary(a, b, Binary::Div)
}

/// `latentact kernel run unary` (registered in the op table, src/op_table.rs).
pub const UNARY_OP: KernelOp = KernelOp {
    name: "unary",
    about: "y = op(x); inputs x; attr op=relu|exp|log|sqrt|rsqrt|abs|neg|sigmoid|tanh|gelu (tanh form; also gelu_tanh)|gelu_erf (exact, erf form)|silu|softplus|square|recip|add_scalar:A|mul_scalar:A|pow_scalar:A|clamp_min:A|clamp_max:A|gt:A",
    run: |inp, attrs| {
        let op_name = attrs.str_or("op", "relu");
        let op = Unary::parse(op_name).ok_or_else(|| shape_err("unary", format!("unknown op {op_name:?}")))?;
        Ok(vec![("y".into(), unary(inp.get("unary", "x")?, op)?)])
    },
};

/// `latentact kernel run binary` (registered in the op table, src/op_table.rs).
pub const BINARY_OP: KernelOp = KernelOp {
    name: "binary",
    about:
        "y = a op b with NumPy broadcasting; inputs a, b; attr op=add|sub|mul|div|max|min|pow|gt",
    run: |inp, attrs| {
        let op_name = attrs.str_or("op", "add");
        let op = Binary::parse(op_name)
            .ok_or_else(|| shape_err("binary", format!("unknown op {op_name:?}")))?;
        Ok(vec![(
            "y".into(),
            binary(inp.get("binary", "a")?, inp.get("binary", "b")?, op)?,
        )])
    },
};

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(
    ctx: &std::sync::Arc<crate::runtime::Context>,
) -> Result<Vec<crate::ops::BenchCase>> {
    let n = 1 << 20;
    let a = Tensor::full(ctx, 1.5, &[1024, 1024]);
    let row = Tensor::full(ctx, 0.5, &[1024]);
    let col = Tensor::full(ctx, 0.5, &[1024, 1]);
    let (a2, a3, a4, a5) = (a.clone(), a.clone(), a.clone(), a.clone());
    let b = Tensor::full(ctx, 0.25, &[1024, 1024]);
    let (g_rows, g_cols) = (Tensor::full(ctx, 0.5, &[960, 512]), a.clone());
    Ok(vec![
        crate::ops::BenchCase {
            // The models' most frequent elementwise op: residual and
            // gradient sums.
            name: "elementwise/add_same_shape".into(),
            shape: vec![1024, 1024],
            flops: Some(n as f64),
            bytes: Some(4.0 * (3 * n) as f64),
            run: Box::new(move || binary(&a5, &b, Binary::Add).map(|_| ())),
        },
        crate::ops::BenchCase {
            name: "elementwise/add_row_broadcast".into(),
            shape: vec![1024, 1024],
            flops: Some(n as f64),
            // Read a and the row, write y.
            bytes: Some(4.0 * (2 * n + 1024) as f64),
            run: Box::new(move || binary(&a, &row, Binary::Add).map(|_| ())),
        },
        crate::ops::BenchCase {
            name: "elementwise/add_general_broadcast".into(),
            shape: vec![1024, 1024],
            flops: Some(n as f64),
            bytes: Some(4.0 * (2 * n + 1024) as f64),
            run: Box::new(move || binary(&a2, &col, Binary::Add).map(|_| ())),
        },
        crate::ops::BenchCase {
            name: "elementwise/gelu_erf".into(),
            shape: vec![1024, 1024],
            flops: None,
            bytes: Some(8.0 * n as f64),
            run: Box::new(move || unary(&a3, Unary::GeluErf).map(|_| ())),
        },
        crate::ops::BenchCase {
            name: "elementwise/gelu_erf_backward".into(),
            shape: vec![1024, 1024],
            flops: None,
            // Read x, y and gy, write gx.
            bytes: Some(16.0 * n as f64),
            run: Box::new(move || unary_backward(&a4, &a4, &a4, Unary::GeluErf).map(|_| ())),
        },
        crate::ops::BenchCase {
            // A bias gradient of the paper preset's tokens (B 32 x T 30).
            name: "elementwise/sum_to_shape_rows".into(),
            shape: vec![960, 512],
            flops: Some((960 * 512) as f64),
            bytes: Some(4.0 * (960 * 512 + 512) as f64),
            run: Box::new(move || sum_to_shape(&g_rows, &[512]).map(|_| ())),
        },
        crate::ops::BenchCase {
            // The general path: a column broadcast's gradient.
            name: "elementwise/sum_to_shape_cols".into(),
            shape: vec![1024, 1024],
            flops: Some(n as f64),
            bytes: Some(4.0 * (n + 1024) as f64),
            run: Box::new(move || sum_to_shape(&g_cols, &[1024, 1]).map(|_| ())),
        },
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcasting_rules() {
        assert_eq!(broadcast_shape(&[2, 3], &[3]), Some(vec![2, 3]));
        assert_eq!(broadcast_shape(&[4, 1, 5], &[3, 1]), Some(vec![4, 3, 5]));
        assert_eq!(broadcast_shape(&[2, 3], &[4]), None);
        assert_eq!(broadcast_strides(&[3, 1], &[4, 3, 5]), vec![0, 1, 0]);
        assert!(
            is_suffix(&[5], &[4, 3, 5])
                && is_suffix(&[1, 3, 5], &[4, 3, 5])
                && is_suffix(&[1], &[4, 3, 5])
        );
        assert!(!is_suffix(&[3, 1], &[4, 3, 5]) && !is_suffix(&[4, 1, 5], &[4, 3, 5]));
    }
}
