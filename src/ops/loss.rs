//! Launchers for kernels/loss.wgsl: per-element loss terms and their
//! gradients. The mean over elements is taken by the autograd layer
//! (`autograd::loss`) with ops::reduce.

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("loss.wgsl");

crate::params! {
    /// Parameters of every entry point of `kernels/loss.wgsl`.
    pub(crate) struct LossParams = Params {
        n: u32,
        // 0 L1, 1 smooth L1, 2 MSE, 3 BCE-with-logits
        kind: u32,
        // smooth-L1 threshold
        beta: f32,
        pos_weight: f32,
        // 1 / number of averaged elements
        inv_count: f32,
        // classes (cross-entropy)
        k: u32,
        // 1: the upstream gradient has one value per element (row)
        per_element: u32,
        pad1: u32,
    }
}

const POINTWISE_TERMS: Kernel<LossParams> = Kernel::new(SOURCE, "pointwise_terms");
const POINTWISE_GRAD: Kernel<LossParams> = Kernel::new(SOURCE, "pointwise_grad");
const CE_TERMS: Kernel<LossParams> = Kernel::new(SOURCE, "ce_terms");
const CE_GRAD: Kernel<LossParams> = Kernel::new(SOURCE, "ce_grad");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    POINTWISE_TERMS.info(),
    POINTWISE_GRAD.info(),
    CE_TERMS.info(),
    CE_GRAD.info(),
];

/// The elementwise loss a fused loss kernel computes (the autograd layer takes the mean).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pointwise {
    /// |x − t|.
    L1,
    /// PyTorch's SmoothL1Loss: quadratic below `beta`, linear above.
    SmoothL1 {
        /// Where the loss turns from quadratic to linear.
        beta: f32,
    },
    /// (x − t)².
    Mse,
    /// BCEWithLogitsLoss with a weight on the positive term.
    BceWithLogits {
        /// Weight of the positive (t = 1) term.
        pos_weight: f32,
    },
}

/// How a loss reduces its per-element (per-row) terms, as PyTorch's
/// `reduction` argument: `Mean` is PyTorch's default.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Reduction {
    /// The terms themselves, shaped like the input (cross-entropy: `[N]`).
    None,
    /// Their mean, `[1]` (cross-entropy: over the rows where the mask is 1).
    #[default]
    Mean,
    /// Their sum, `[1]`.
    Sum,
}

impl Reduction {
    /// `none`, `mean` or `sum`.
    pub fn parse(s: &str) -> Result<Reduction> {
        match s {
            "none" => Ok(Reduction::None),
            "mean" => Ok(Reduction::Mean),
            "sum" => Ok(Reduction::Sum),
            other => Err(shape_err(
                "loss",
                format!("reduction={other:?} is not one of none, mean, sum"),
            )),
        }
    }
}

/// Whether `upstream` is one value (false) or one per element of `shape`
/// (true), or an error naming both shapes.
fn upstream_layout(op: &str, upstream: &Tensor, shape: &[usize]) -> Result<bool> {
    if upstream.numel() == 1 {
        return Ok(false);
    }
    if upstream.shape() == shape {
        return Ok(true);
    }
    Err(shape_err(
        op,
        format!(
            "upstream gradient {:?} must have one element or the terms' shape {shape:?}",
            upstream.shape()
        ),
    ))
}

impl Pointwise {
    fn params(self, n: usize, inv_count: f32, per_element: bool) -> LossParams {
        let (kind, beta, pw) = match self {
            Pointwise::L1 => (0, 1.0, 1.0),
            Pointwise::SmoothL1 { beta } => (1, beta, 1.0),
            Pointwise::Mse => (2, 1.0, 1.0),
            Pointwise::BceWithLogits { pos_weight } => (3, 1.0, pos_weight),
        };
        LossParams {
            n: n as u32,
            kind,
            beta,
            pos_weight: pw,
            inv_count,
            k: 0,
            per_element: per_element as u32,
            pad1: 0,
        }
    }
}

fn check_pair(op: &str, x: &Tensor, target: &Tensor) -> Result<()> {
    x.expect_dtype(op, "input", DType::F32)?;
    target.expect_dtype(op, "target", DType::F32)?;
    if x.shape() != target.shape() {
        return Err(shape_err(
            op,
            format!(
                "input {:?} and target {:?} must have the same shape",
                x.shape(),
                target.shape()
            ),
        ));
    }
    Ok(())
}

/// Per-element loss terms, same shape as `x`.
pub fn pointwise_terms(x: &Tensor, target: &Tensor, kind: Pointwise) -> Result<Tensor> {
    let name = format!("{kind:?} {:?}", x.shape());
    check_pair(&name, x, target)?;
    let out = Tensor::empty(x.ctx(), x.shape(), DType::F32);
    let n = x.numel();
    x.ctx()
        .launch(&POINTWISE_TERMS)
        .label(&name)
        .params(&kind.params(n, 1.0, false))
        .bind(&[x.buffer(), target.buffer(), out.buffer()])
        .grid(grid_1d((n as u32).div_ceil(256)))?;
    Ok(out)
}

/// d(inv_count * sum(upstream * terms)) / dx, with `upstream` one value
/// (a reduced loss) or one per element of x (reduction='none').
pub fn pointwise_grad(
    x: &Tensor,
    target: &Tensor,
    kind: Pointwise,
    upstream: &Tensor,
    inv_count: f32,
) -> Result<Tensor> {
    let name = format!("{kind:?} backward {:?}", x.shape());
    check_pair(&name, x, target)?;
    let per_element = upstream_layout(&name, upstream, x.shape())?;
    let out = Tensor::empty(x.ctx(), x.shape(), DType::F32);
    let n = x.numel();
    x.ctx()
        .launch(&POINTWISE_GRAD)
        .label(&name)
        .params(&kind.params(n, inv_count, per_element))
        .bind(&[x.buffer(), target.buffer(), out.buffer(), upstream.buffer()])
        .grid(grid_1d((n as u32).div_ceil(256)))?;
    Ok(out)
}

fn check_ce(op: &str, logits: &Tensor, labels: &Tensor, mask: &Tensor) -> Result<(usize, usize)> {
    logits.expect_dtype(op, "logits", DType::F32)?;
    labels.expect_dtype(op, "labels", DType::U32)?;
    mask.expect_dtype(op, "mask", DType::F32)?;
    if logits.rank() != 2 || labels.shape() != [logits.dim(0)] || mask.shape() != [logits.dim(0)] {
        return Err(shape_err(
            op,
            format!(
                "need logits [N, K], labels [N], mask [N]; got {:?}, {:?}, {:?}",
                logits.shape(),
                labels.shape(),
                mask.shape()
            ),
        ));
    }
    Ok((logits.dim(0), logits.dim(1)))
}

fn ce_params(n: usize, k: usize, inv_count: f32, per_element: bool) -> LossParams {
    LossParams {
        n: n as u32,
        kind: 0,
        beta: 0.0,
        pos_weight: 0.0,
        inv_count,
        k: k as u32,
        per_element: per_element as u32,
        pad1: 0,
    }
}

/// Per-row masked cross-entropy terms `mask * (logsumexp(row) - row[label])`.
/// Labels >= K are clamped to K-1 on the device; loaders validate ids first.
pub fn cross_entropy_terms(logits: &Tensor, labels: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let name = format!("cross_entropy {:?}", logits.shape());
    let (n, k) = check_ce(&name, logits, labels, mask)?;
    let out = Tensor::empty(logits.ctx(), &[n], DType::F32);
    logits
        .ctx()
        .launch(&CE_TERMS)
        .label(&name)
        .params(&ce_params(n, k, 1.0, false))
        .bind(&[
            logits.buffer(),
            labels.buffer(),
            out.buffer(),
            mask.buffer(),
        ])
        .grid(grid_1d((n as u32).div_ceil(64)))?;
    Ok(out)
}

/// Gradient of inv_count * sum(upstream * cross_entropy_terms) w.r.t. the
/// logits, with `upstream` one value or one per row (reduction='none').
pub fn cross_entropy_grad(
    logits: &Tensor,
    labels: &Tensor,
    mask: &Tensor,
    upstream: &Tensor,
    inv_count: f32,
) -> Result<Tensor> {
    let name = format!("cross_entropy backward {:?}", logits.shape());
    let (n, k) = check_ce(&name, logits, labels, mask)?;
    let per_element = upstream_layout(&name, upstream, &[n])?;
    let out = Tensor::empty(logits.ctx(), logits.shape(), DType::F32);
    logits
        .ctx()
        .launch(&CE_GRAD)
        .label(&name)
        .params(&ce_params(n, k, inv_count, per_element))
        .bind(&[
            logits.buffer(),
            labels.buffer(),
            out.buffer(),
            mask.buffer(),
            upstream.buffer(),
        ])
        .grid(grid_1d((n as u32).div_ceil(64)))?;
    Ok(out)
}

/// Every label must name one of the `k` classes: the kernels clamp an
/// out-of-range label to k − 1 (so they never read outside a row), which
/// would give a plausible wrong loss. Reads the labels back, so this is
/// for the command line, not the training loop (whose data loaders
/// validate the ids).
pub fn check_labels_in_range(labels: &Tensor, k: usize) -> Result<()> {
    if labels.dtype() != DType::U32 {
        return Err(shape_err(
            "cross_entropy",
            format!("labels must be integers, got {:?}", labels.dtype()),
        ));
    }
    let v = labels.to_vec_u32()?;
    if let Some(i) = v.iter().position(|&l| l as usize >= k) {
        return Err(shape_err(
            "cross_entropy",
            format!(
                "label {} at row {i} is out of range for {k} classes (labels must be 0..{k})",
                v[i] as i64 - if v[i] == u32::MAX { 1 << 32 } else { 0 }
            ),
        ));
    }
    Ok(())
}

/// `latentact kernel run loss` (registered in the op table, src/op_table.rs).
pub const LOSS_OP: KernelOp = KernelOp {
    name: "loss",
    about: "PyTorch's L1Loss / SmoothL1Loss(beta) / MSELoss / BCEWithLogitsLoss(pos_weight); inputs x, target (same shape); attrs kind=l1|smooth_l1|mse|bce (mse), beta (1), pos_weight (1), reduction=none|mean|sum (mean) -> loss (x's shape for none, else [1])",
    run: |inp, attrs| {
        let kind = pointwise_kind(attrs)?;
        let reduction = Reduction::parse(attrs.str_or("reduction", "mean"))?;
        let (x, t) = (inp.get("loss", "x")?, inp.get("loss", "target")?);
        Ok(vec![("loss".into(), pointwise_loss(x, t, kind, reduction)?)])
    },
};

/// `latentact kernel run cross_entropy` (registered in the op table, src/op_table.rs).
pub const CROSS_ENTROPY_OP: KernelOp = KernelOp {
    name: "cross_entropy",
    about: "PyTorch's cross_entropy of logits [N,K] against labels [N] (integer), rows weighted by an optional mask [N] (0 drops a row, like ignore_index); attr reduction=none|mean|sum (mean: over the rows with mask 1) -> loss ([N] for none, else [1])",
    run: |inp, attrs| {
        let logits = inp.get("cross_entropy", "logits")?;
        let labels = inp.get("cross_entropy", "labels")?;
        check_labels_in_range(labels, *logits.shape().last().unwrap_or(&0))?;
        let reduction = Reduction::parse(attrs.str_or("reduction", "mean"))?;
        let mask = match inp.opt("mask") {
            Some(m) => m.clone(),
            None => Tensor::full(logits.ctx(), 1.0, &[logits.dim(0)]),
        };
        Ok(vec![("loss".into(), cross_entropy_loss(logits, labels, &mask, reduction)?)])
    },
};

/// The pointwise loss of a `kernel run`'s attrs kind, beta and pos_weight.
pub fn pointwise_kind(attrs: &crate::ops::registry::Attrs) -> Result<Pointwise> {
    Ok(match attrs.str_or("kind", "mse") {
        "l1" => Pointwise::L1,
        "smooth_l1" => Pointwise::SmoothL1 {
            beta: attrs.f32_or("beta", 1.0)?,
        },
        "mse" => Pointwise::Mse,
        "bce" => Pointwise::BceWithLogits {
            pos_weight: attrs.f32_or("pos_weight", 1.0)?,
        },
        other => {
            return Err(shape_err(
                "loss",
                format!("unknown kind {other:?} (l1, smooth_l1, mse, bce)"),
            ))
        }
    })
}

/// A pointwise loss reduced as PyTorch's `reduction`: the terms (none), or
/// their mean or sum as `[1]`.
pub fn pointwise_loss(
    x: &Tensor,
    target: &Tensor,
    kind: Pointwise,
    reduction: Reduction,
) -> Result<Tensor> {
    let terms = pointwise_terms(x, target, kind)?;
    let n = terms.numel();
    let sum = || crate::ops::reduce::sum(&terms.reshape(&[n])?, 0, true);
    match reduction {
        Reduction::None => Ok(terms),
        Reduction::Sum => sum(),
        Reduction::Mean => crate::ops::elementwise::unary(
            &sum()?,
            crate::ops::elementwise::Unary::MulScalar(1.0 / n.max(1) as f32),
        ),
    }
}

/// Masked cross-entropy reduced as PyTorch's `reduction`: the per-row terms
/// `mask * ce` (none, `[N]`), their sum, or their sum over sum(mask) (mean;
/// 0 rather than NaN when every row is masked).
pub fn cross_entropy_loss(
    logits: &Tensor,
    labels: &Tensor,
    mask: &Tensor,
    reduction: Reduction,
) -> Result<Tensor> {
    use crate::ops::{elementwise as ew, reduce};
    let terms = cross_entropy_terms(logits, labels, mask)?;
    match reduction {
        Reduction::None => Ok(terms),
        Reduction::Sum => reduce::sum(&terms, 0, true),
        Reduction::Mean => {
            let count = ew::unary(&reduce::sum(mask, 0, true)?, ew::Unary::ClampMin(1.0))?;
            ew::div(&reduce::sum(&terms, 0, true)?, &count)
        }
    }
}

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(
    ctx: &std::sync::Arc<crate::runtime::Context>,
) -> Result<Vec<crate::ops::BenchCase>> {
    // The contact BCE of a small-preset batch: 32 clips x 30 frames x 778 vertices.
    let shape = [32usize, 30, 778];
    let x = Tensor::full(ctx, 0.3, &shape);
    let t = Tensor::full(ctx, 1.0, &shape);
    let up = Tensor::full(ctx, 1.0, &[1]);
    let n = x.numel();
    // reduction='none': one upstream value per element.
    let (x2, t2, up_all) = (x.clone(), t.clone(), Tensor::full(ctx, 1.0, &shape));
    Ok(vec![
        crate::ops::BenchCase {
            name: "loss/bce_with_logits_fwd_bwd".into(),
            shape: shape.to_vec(),
            flops: None,
            bytes: None,
            run: Box::new(move || {
                let kind = Pointwise::BceWithLogits { pos_weight: 5.0 };
                pointwise_terms(&x, &t, kind)?;
                pointwise_grad(&x, &t, kind, &up, 1.0 / n as f32).map(|_| ())
            }),
        },
        crate::ops::BenchCase {
            name: "loss/bce_with_logits_grad_per_element".into(),
            shape: shape.to_vec(),
            flops: None,
            bytes: None,
            run: Box::new(move || {
                let kind = Pointwise::BceWithLogits { pos_weight: 5.0 };
                pointwise_grad(&x2, &t2, kind, &up_all, 1.0).map(|_| ())
            }),
        },
    ])
}
