//! Launchers for kernels/loss.wgsl: per-element loss terms and their
//! gradients. The mean over elements is taken by the autograd layer
//! (`autograd::loss`) with ops::reduce.

use crate::runtime::{grid_1d, shape_err, DType, KernelSpec, Result, Tensor};

const SOURCE: &str = include_str!("../../kernels/loss.wgsl");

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

impl Pointwise {
    fn params(self, n: usize, inv_count: f32) -> [u32; 8] {
        let (kind, beta, pw) = match self {
            Pointwise::L1 => (0, 1.0, 1.0),
            Pointwise::SmoothL1 { beta } => (1, beta, 1.0),
            Pointwise::Mse => (2, 1.0, 1.0),
            Pointwise::BceWithLogits { pos_weight } => (3, 1.0, pos_weight),
        };
        [
            n as u32,
            kind,
            f32::to_bits(beta),
            f32::to_bits(pw),
            inv_count.to_bits(),
            0,
            0,
            0,
        ]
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
    let spec = KernelSpec {
        key: "loss/pointwise_terms",
        source: SOURCE,
        entry: "pointwise_terms",
        constants: &[],
    };
    let n = x.numel();
    x.ctx().dispatch(
        &name,
        &spec,
        &kind.params(n, 1.0),
        &[x.buffer(), target.buffer(), out.buffer()],
        grid_1d((n as u32).div_ceil(256)),
    )?;
    Ok(out)
}

/// d(upstream * inv_count * sum(terms)) / dx, with `upstream` a 1-element tensor.
pub fn pointwise_grad(
    x: &Tensor,
    target: &Tensor,
    kind: Pointwise,
    upstream: &Tensor,
    inv_count: f32,
) -> Result<Tensor> {
    let name = format!("{kind:?} backward {:?}", x.shape());
    check_pair(&name, x, target)?;
    if upstream.numel() != 1 {
        return Err(shape_err(
            &name,
            format!(
                "upstream gradient must have one element, got {:?}",
                upstream.shape()
            ),
        ));
    }
    let out = Tensor::empty(x.ctx(), x.shape(), DType::F32);
    let spec = KernelSpec {
        key: "loss/pointwise_grad",
        source: SOURCE,
        entry: "pointwise_grad",
        constants: &[],
    };
    let n = x.numel();
    x.ctx().dispatch(
        &name,
        &spec,
        &kind.params(n, inv_count),
        &[x.buffer(), target.buffer(), out.buffer(), upstream.buffer()],
        grid_1d((n as u32).div_ceil(256)),
    )?;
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

fn ce_params(n: usize, k: usize, inv_count: f32) -> [u32; 8] {
    [n as u32, 0, 0, 0, inv_count.to_bits(), k as u32, 0, 0]
}

/// Per-row masked cross-entropy terms `mask * (logsumexp(row) - row[label])`.
/// Labels >= K are clamped to K-1 on the device; loaders validate ids first.
pub fn cross_entropy_terms(logits: &Tensor, labels: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let name = format!("cross_entropy {:?}", logits.shape());
    let (n, k) = check_ce(&name, logits, labels, mask)?;
    let out = Tensor::empty(logits.ctx(), &[n], DType::F32);
    let spec = KernelSpec {
        key: "loss/ce_terms",
        source: SOURCE,
        entry: "ce_terms",
        constants: &[],
    };
    logits.ctx().dispatch(
        &name,
        &spec,
        &ce_params(n, k, 1.0),
        &[
            logits.buffer(),
            labels.buffer(),
            out.buffer(),
            mask.buffer(),
        ],
        grid_1d((n as u32).div_ceil(64)),
    )?;
    Ok(out)
}

/// Gradient of upstream * inv_count * sum(cross_entropy_terms) w.r.t. the logits.
pub fn cross_entropy_grad(
    logits: &Tensor,
    labels: &Tensor,
    mask: &Tensor,
    upstream: &Tensor,
    inv_count: f32,
) -> Result<Tensor> {
    let name = format!("cross_entropy backward {:?}", logits.shape());
    let (n, k) = check_ce(&name, logits, labels, mask)?;
    if upstream.numel() != 1 {
        return Err(shape_err(
            &name,
            format!(
                "upstream gradient must have one element, got {:?}",
                upstream.shape()
            ),
        ));
    }
    let out = Tensor::empty(logits.ctx(), logits.shape(), DType::F32);
    let spec = KernelSpec {
        key: "loss/ce_grad",
        source: SOURCE,
        entry: "ce_grad",
        constants: &[],
    };
    logits.ctx().dispatch(
        &name,
        &spec,
        &ce_params(n, k, inv_count),
        &[
            logits.buffer(),
            labels.buffer(),
            out.buffer(),
            mask.buffer(),
            upstream.buffer(),
        ],
        grid_1d((n as u32).div_ceil(64)),
    )?;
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

/// This family's ops for `latentact kernel run`.
pub fn cli_ops() -> Vec<crate::ops::registry::KernelOp> {
    use crate::ops::registry::KernelOp;
    vec![
        KernelOp {
            name: "loss",
            about: "per-element loss terms; inputs x, target; attr kind=l1|smooth_l1|mse|bce, beta, pos_weight -> terms",
            run: |inp, attrs| {
                let kind = match attrs.str_or("kind", "mse") {
                    "l1" => Pointwise::L1,
                    "smooth_l1" => Pointwise::SmoothL1 { beta: attrs.f32_or("beta", 1.0)? },
                    "mse" => Pointwise::Mse,
                    "bce" => Pointwise::BceWithLogits { pos_weight: attrs.f32_or("pos_weight", 1.0)? },
                    other => return Err(shape_err("loss", format!("unknown kind {other:?} (l1, smooth_l1, mse, bce)"))),
                };
                Ok(vec![("terms".into(), pointwise_terms(inp.get("loss", "x")?, inp.get("loss", "target")?, kind)?)])
            },
        },
        KernelOp {
            name: "cross_entropy",
            about: "masked cross-entropy terms per row; inputs logits [N,K], labels [N] (integer), optional mask [N] -> terms",
            run: |inp, _| {
                let logits = inp.get("cross_entropy", "logits")?;
                let labels = inp.get("cross_entropy", "labels")?;
                check_labels_in_range(labels, *logits.shape().last().unwrap_or(&0))?;
                let mask = match inp.opt("mask") {
                    Some(m) => m.clone(),
                    None => Tensor::full(logits.ctx(), 1.0, &[logits.dim(0)]),
                };
                Ok(vec![("terms".into(), cross_entropy_terms(logits, inp.get("cross_entropy", "labels")?, &mask)?)])
            },
        },
    ]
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
    Ok(vec![crate::ops::BenchCase {
        name: "loss/bce_with_logits_fwd_bwd".into(),
        shape: shape.to_vec(),
        flops: None,
        bytes: None,
        run: Box::new(move || {
            let kind = Pointwise::BceWithLogits { pos_weight: 5.0 };
            pointwise_terms(&x, &t, kind)?;
            pointwise_grad(&x, &t, kind, &up, 1.0 / n as f32).map(|_| ())
        }),
    }])
}
