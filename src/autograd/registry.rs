//! Differentiable versions of the `kernel run` ops, for
//! `latentact kernel run NAME --backward GRAD.safetensors`: the op runs on a
//! tape with every float input as a leaf, the output gradients come from the
//! file, and the input gradients are written out as `grad.<input>`.

use std::collections::BTreeMap;

use crate::autograd::{
    attention, elementwise as ag, layernorm, loss, matmul, reduce, shape, softmax, Tape, Var,
};
use crate::ops::elementwise::{Binary, Unary};
use crate::ops::matmul::Activation;
use crate::ops::registry::Attrs;
use crate::runtime::{shape_err, Result};

/// Named inputs of a differentiable run, as tape variables.
pub struct VarInputs {
    /// The tape the variables live on.
    pub tape: Tape,
    /// The inputs by name.
    pub vars: BTreeMap<String, Var>,
}

impl VarInputs {
    /// The input `name` of op `op`, or an error that lists the inputs there are.
    pub fn get(&self, op: &str, name: &str) -> Result<&Var> {
        self.vars.get(name).ok_or_else(|| {
            let have: Vec<&str> = self.vars.keys().map(|s| s.as_str()).collect();
            shape_err(
                op,
                format!("input tensor {name:?} is missing (the file has {have:?})"),
            )
        })
    }
}

/// A differentiable op that `kernel run` can call by name.
pub struct GradOp {
    /// The op's name.
    pub name: &'static str,
    #[allow(clippy::type_complexity)]
    /// Runs the op on named inputs and attributes; returns its named outputs.
    pub run: fn(&VarInputs, &Attrs) -> Result<Vec<(String, Var)>>,
}

/// Every op with a backward that `kernel run --backward` can drive. Families
/// add theirs beside their forward (`cli_ops`).
pub fn all() -> Vec<GradOp> {
    let mut ops = vec![
        GradOp {
            name: "unary",
            run: |inp, attrs| {
                let name = attrs.str_or("op", "relu");
                let op = Unary::parse(name)
                    .ok_or_else(|| shape_err("unary", format!("unknown op {name:?}")))?;
                Ok(vec![("y".into(), ag::unary(inp.get("unary", "x")?, op)?)])
            },
        },
        GradOp {
            name: "binary",
            run: |inp, attrs| {
                let name = attrs.str_or("op", "add");
                let op = Binary::parse(name)
                    .ok_or_else(|| shape_err("binary", format!("unknown op {name:?}")))?;
                Ok(vec![(
                    "y".into(),
                    ag::binary(inp.get("binary", "a")?, inp.get("binary", "b")?, op)?,
                )])
            },
        },
        GradOp {
            name: "loss",
            run: |inp, attrs| {
                let x = inp.get("loss", "x")?;
                let target = &inp.get("loss", "target")?.value;
                let kind = crate::ops::loss::pointwise_kind(attrs)?;
                let reduction =
                    crate::ops::loss::Reduction::parse(attrs.str_or("reduction", "mean"))?;
                Ok(vec![(
                    "loss".into(),
                    loss::pointwise_reduced(x, target, kind, reduction)?,
                )])
            },
        },
        GradOp {
            name: "matmul",
            run: |inp, attrs| {
                let act_name = attrs.str_or("activation", "none");
                let act = Activation::parse(act_name).ok_or_else(|| {
                    shape_err("matmul", format!("unknown activation {act_name:?}"))
                })?;
                let bias = inp.vars.get("bias");
                let y = matmul::matmul_var(
                    inp.get("matmul", "a")?,
                    inp.get("matmul", "b")?,
                    bias,
                    attrs.bool("trans_a")?,
                    attrs.bool("trans_b")?,
                    act,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "attention",
            run: |inp, attrs| {
                let scale = match attrs.get("scale") {
                    Some(_) => Some(attrs.f32_or("scale", 1.0)?),
                    None => None,
                };
                let mask = inp.vars.get("mask").map(|m| m.value.clone());
                let y = attention::attention_var(
                    inp.get("attention", "q")?,
                    inp.get("attention", "k")?,
                    inp.get("attention", "v")?,
                    mask.as_ref(),
                    scale,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "softmax",
            run: |inp, attrs| {
                let x = inp.get("softmax", "x")?;
                let axis = attrs.axis_or("softmax", "axis", -1, x.shape())?;
                Ok(vec![("y".into(), along_axis(x, axis, softmax::softmax)?)])
            },
        },
        GradOp {
            name: "log_softmax",
            run: |inp, attrs| {
                let x = inp.get("log_softmax", "x")?;
                let axis = attrs.axis_or("log_softmax", "axis", -1, x.shape())?;
                Ok(vec![(
                    "y".into(),
                    along_axis(x, axis, softmax::log_softmax)?,
                )])
            },
        },
        GradOp {
            name: "layer_norm",
            run: |inp, attrs| {
                let y = layernorm::layer_norm_var(
                    inp.get("layer_norm", "x")?,
                    inp.vars.get("weight"),
                    inp.vars.get("bias"),
                    attrs.f32_or("eps", crate::ops::layernorm::DEFAULT_EPS)?,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "sum",
            run: |inp, attrs| {
                let y = reduce::sum(
                    inp.get("sum", "x")?,
                    attrs.i64_or("axis", -1)? as isize,
                    attrs.bool("keepdim")?,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "mean",
            run: |inp, attrs| {
                let y = reduce::mean(
                    inp.get("mean", "x")?,
                    attrs.i64_or("axis", -1)? as isize,
                    attrs.bool("keepdim")?,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "max",
            run: |inp, attrs| {
                let y = reduce::max(
                    inp.get("max", "x")?,
                    attrs.i64_or("axis", -1)? as isize,
                    attrs.bool("keepdim")?,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "cross_entropy",
            run: |inp, attrs| {
                let logits = inp.get("cross_entropy", "logits")?;
                let labels = &inp.get("cross_entropy", "labels")?.value;
                crate::ops::loss::check_labels_in_range(
                    labels,
                    *logits.value.shape().last().unwrap_or(&0),
                )?;
                let mask = inp.vars.get("mask").map(|m| m.value.clone());
                let reduction =
                    crate::ops::loss::Reduction::parse(attrs.str_or("reduction", "mean"))?;
                Ok(vec![(
                    "loss".into(),
                    loss::cross_entropy_reduced(logits, labels, mask.as_ref(), reduction)?,
                )])
            },
        },
        GradOp {
            name: "gather",
            run: |inp, attrs| {
                let x = inp.get("gather", "x")?;
                let idx = &inp.get("gather", "indices")?.value;
                let axis = attrs.axis_or("gather", "axis", 0, x.shape())?;
                crate::ops::shape::checked_host_indices("gather", &x.value, axis, idx)?;
                Ok(vec![("y".into(), shape::gather(x, axis, idx)?)])
            },
        },
        GradOp {
            name: "gather_elements",
            run: |inp, attrs| {
                let x = inp.get("gather_elements", "x")?;
                let idx = &inp.get("gather_elements", "index")?.value;
                let axis = attrs.axis_or("gather_elements", "axis", 0, x.shape())?;
                crate::ops::shape::checked_elements_index(x.shape(), axis, idx)?;
                Ok(vec![("y".into(), shape::gather_elements(x, axis, idx)?)])
            },
        },
        GradOp {
            name: "embedding",
            run: |inp, _| {
                let idx = &inp.get("embedding", "indices")?.value;
                Ok(vec![(
                    "y".into(),
                    shape::embedding(inp.get("embedding", "table")?, idx)?,
                )])
            },
        },
        GradOp {
            name: "concat",
            run: |inp, attrs| {
                let mut xs = Vec::new();
                while let Some(v) = inp.vars.get(&format!("x{}", xs.len())) {
                    xs.push(v);
                }
                if xs.is_empty() {
                    inp.get("concat", "x0")?;
                }
                let axis = attrs.axis_or("concat", "axis", 0, xs[0].shape())?;
                Ok(vec![("y".into(), shape::concat(&xs, axis)?)])
            },
        },
        GradOp {
            name: "slice",
            run: |inp, attrs| {
                let x = inp.get("slice", "x")?;
                let (axis, start, end, step) = crate::ops::shape::slice_attrs(x.shape(), attrs)?;
                Ok(vec![(
                    "y".into(),
                    shape::slice_step(x, axis, start, end, step)?,
                )])
            },
        },
        GradOp {
            name: "permute",
            run: |inp, attrs| {
                let x = inp.get("permute", "x")?;
                let perm = attrs
                    .axis_list("permute", "perm", x.shape())?
                    .ok_or_else(|| shape_err("permute", "attribute perm is required"))?;
                Ok(vec![("y".into(), shape::permute(x, &perm)?)])
            },
        },
        GradOp {
            name: "transpose",
            run: |inp, attrs| {
                let x = inp.get("transpose", "x")?;
                let d0 = attrs.axis_or("transpose", "dim0", 0, x.shape())?;
                let d1 = attrs.axis_or("transpose", "dim1", 1, x.shape())?;
                Ok(vec![("y".into(), shape::transpose(x, d0, d1)?)])
            },
        },
        GradOp {
            name: "repeat",
            run: |inp, attrs| {
                let reps = attrs
                    .usize_list("repeats")?
                    .ok_or_else(|| shape_err("repeat", "attribute repeats is required"))?;
                Ok(vec![(
                    "y".into(),
                    shape::repeat(inp.get("repeat", "x")?, &reps)?,
                )])
            },
        },
        GradOp {
            name: "lbs",
            run: lbs_with_grad,
        },
        GradOp {
            name: "conv3d",
            run: |inp, attrs| {
                let y = crate::autograd::conv3d::conv3d_strided(
                    inp.get("conv3d", "x")?,
                    inp.get("conv3d", "weight")?,
                    inp.vars.get("bias"),
                    attrs.u32_or("padding", 0)? as usize,
                    crate::ops::conv3d::stride_attr(attrs)?,
                    attrs.bool("relu")?,
                )?;
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "maxpool3d",
            run: |inp, _| {
                let x = inp.get("maxpool3d", "x")?;
                // The indices are an integer output: a constant of the tape.
                let (y, idx) = crate::autograd::conv3d::maxpool3d_with_indices(x)?;
                Ok(vec![
                    ("y".into(), y),
                    ("indices".into(), inp.tape.constant(idx)),
                ])
            },
        },
        GradOp {
            name: "gumbel_softmax",
            run: |inp, attrs| {
                use crate::autograd::vq;
                let logits = inp.get("gumbel_softmax", "logits")?;
                let (tau, hard) = (attrs.f32_or("tau", 1.0)?, attrs.bool("hard")?);
                let noise = inp.vars.get("noise").map(|v| &v.value);
                let uniform = inp.vars.get("uniform").map(|v| &v.value);
                let y = match crate::ops::gumbel::given_noise(noise, uniform, attrs)? {
                    Some((g, kind)) => vq::gumbel_softmax_given(logits, g, kind, tau, hard)?,
                    None => vq::gumbel_softmax(
                        logits,
                        tau,
                        attrs.u32_or("seed", 0)?,
                        attrs.u32_or("offset", 0)?,
                        hard,
                    )?,
                };
                Ok(vec![("y".into(), y)])
            },
        },
        GradOp {
            name: "vq_nearest",
            run: |inp, _| {
                let x = inp.get("vq_nearest", "x")?;
                let c = inp.get("vq_nearest", "codebook")?;
                let dist = crate::autograd::vq::vq_distances(x, c)?;
                let idx = crate::ops::vq::argmin_rows(&dist.value)?;
                Ok(vec![
                    ("indices".into(), inp.tape.constant(idx)),
                    ("distances".into(), dist),
                ])
            },
        },
    ];
    ops.sort_by_key(|o| o.name);
    ops
}

/// The `kernel list` ops that have no backward, each with the reason: an
/// output that is an integer index, or noise and diffusion steps, which
/// diffusion never differentiates.
pub const WITHOUT_BACKWARD: &[(&str, &str)] = &[
    (
        "gumbel_max",
        "its only output is an integer index (the argmax of the perturbed logits), which has no gradient; use gumbel_softmax for a differentiable sample",
    ),
    ("normal", "its output is noise, which depends on no input"),
    (
        "q_sample",
        "diffusion trains the denoiser on its predicted x0; x_t enters the tape as a constant",
    ),
    (
        "sampler_step",
        "sampling runs without gradients; training differentiates the denoiser's x0, not the reverse step",
    ),
];

/// Why the op called `name` has no backward, when it is one of `WITHOUT_BACKWARD`.
pub fn why_no_backward(name: &str) -> Option<&'static str> {
    WITHOUT_BACKWARD
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, why)| *why)
}

/// `f` (a last-axis op) along `axis` on the tape: the axis is swapped to the
/// end and back.
fn along_axis(x: &Var, axis: usize, f: impl Fn(&Var) -> Result<Var>) -> Result<Var> {
    let last = x.shape().len().saturating_sub(1);
    if axis == last {
        return f(x);
    }
    shape::transpose(&f(&shape::transpose(x, axis, last)?)?, axis, last)
}

/// The differentiable op called `name`.
pub fn find(name: &str) -> Option<GradOp> {
    all().into_iter().find(|o| o.name == name)
}

/// MANO skinning: pose, betas and trans are differentiated; the model arrays
/// (inputs named as in the MANO file) are constants.
fn lbs_with_grad(inp: &VarInputs, _: &Attrs) -> Result<Vec<(String, Var)>> {
    use crate::autograd::lbs::{keypoints21, mano_lbs, ManoGradModel};
    use crate::ops::lbs::{fingertips_from, ManoArrays, ManoModel};
    use crate::runtime::HostTensor;
    let mut named = BTreeMap::new();
    for key in [
        "v_template",
        "shapedirs",
        "posedirs",
        "J_regressor",
        "weights",
        "kintree_parents",
    ] {
        named.insert(
            key.to_string(),
            HostTensor::from_device(&inp.get("lbs", key)?.value)?,
        );
    }
    let pose = inp.get("lbs", "pose")?;
    let ctx = pose.value.ctx().clone();
    let model = ManoModel::new(&ctx, ManoArrays::from_named(&named)?)?;
    let model = ManoGradModel::new(&ctx, std::sync::Arc::new(model))?;
    let tips = fingertips_from(inp.vars.get("fingertips").map(|v| &v.value))?;
    let (v, j) = mano_lbs(
        &model,
        pose,
        inp.get("lbs", "betas")?,
        inp.get("lbs", "trans")?,
    )?;
    let kp = keypoints21(&v, &j, &tips)?;
    Ok(vec![
        ("vertices".into(), v),
        ("joints".into(), j),
        ("keypoints21".into(), kp),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every op of `kernel list` takes --backward, or is listed with the
    /// reason it has none; none is both, and no backward lacks a forward.
    #[test]
    fn every_kernel_run_op_has_a_backward_or_a_reason() {
        let forward: Vec<&str> = crate::ops::registry::all().iter().map(|o| o.name).collect();
        let backward: Vec<&str> = all().iter().map(|o| o.name).collect();
        for name in &forward {
            let has = backward.contains(name);
            let why = why_no_backward(name);
            assert!(
                has != why.is_some(),
                "{name}: backward {has}, reason for none {why:?}"
            );
        }
        for name in backward
            .iter()
            .chain(WITHOUT_BACKWARD.iter().map(|(n, _)| n))
        {
            assert!(forward.contains(name), "{name} is not a kernel run op");
        }
    }
}
