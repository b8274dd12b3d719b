//! The backward side of the `kernel run` ops, for
//! `latentact kernel run NAME --backward GRAD.safetensors`: the op runs on a
//! tape with every float input as a leaf, the output gradients come from the
//! file, and the input gradients are written out as `grad.<input>`. The op
//! table (`crate::op_table`) pairs each of these with its forward.

use std::collections::BTreeMap;

use crate::autograd::diffusion::{self, TapeNoise};
use crate::autograd::{
    attention, elementwise as ag, layernorm, loss, matmul, reduce, shape, softmax, Tape, Var,
};
use crate::ops::diffusion::{Noise, StepCoefs};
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

/// Runs an op on the tape from named inputs and attributes; returns its
/// named outputs.
pub type GradFn = fn(&VarInputs, &Attrs) -> Result<Vec<(String, Var)>>;

/// The backward of `kernel run unary`.
pub const UNARY: GradFn = |inp, attrs| {
    let name = attrs.str_or("op", "relu");
    let op =
        Unary::parse(name).ok_or_else(|| shape_err("unary", format!("unknown op {name:?}")))?;
    Ok(vec![("y".into(), ag::unary(inp.get("unary", "x")?, op)?)])
};

/// The backward of `kernel run binary`.
pub const BINARY: GradFn = |inp, attrs| {
    let name = attrs.str_or("op", "add");
    let op =
        Binary::parse(name).ok_or_else(|| shape_err("binary", format!("unknown op {name:?}")))?;
    Ok(vec![(
        "y".into(),
        ag::binary(inp.get("binary", "a")?, inp.get("binary", "b")?, op)?,
    )])
};

/// The backward of `kernel run loss`.
pub const LOSS: GradFn = |inp, attrs| {
    let x = inp.get("loss", "x")?;
    let target = &inp.get("loss", "target")?.value;
    let kind = crate::ops::loss::pointwise_kind(attrs)?;
    let reduction = crate::ops::loss::Reduction::parse(attrs.str_or("reduction", "mean"))?;
    Ok(vec![(
        "loss".into(),
        loss::pointwise_reduced(x, target, kind, reduction)?,
    )])
};

/// The backward of `kernel run matmul`.
pub const MATMUL: GradFn = |inp, attrs| {
    let act_name = attrs.str_or("activation", "none");
    let act = Activation::parse(act_name)
        .ok_or_else(|| shape_err("matmul", format!("unknown activation {act_name:?}")))?;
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
};

/// The backward of `kernel run attention`.
pub const ATTENTION: GradFn = |inp, attrs| {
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
};

/// The backward of `kernel run softmax`.
pub const SOFTMAX: GradFn = |inp, attrs| {
    let x = inp.get("softmax", "x")?;
    let axis = attrs.axis_or("softmax", "axis", -1, x.shape())?;
    Ok(vec![("y".into(), along_axis(x, axis, softmax::softmax)?)])
};

/// The backward of `kernel run log_softmax`.
pub const LOG_SOFTMAX: GradFn = |inp, attrs| {
    let x = inp.get("log_softmax", "x")?;
    let axis = attrs.axis_or("log_softmax", "axis", -1, x.shape())?;
    Ok(vec![(
        "y".into(),
        along_axis(x, axis, softmax::log_softmax)?,
    )])
};

/// The backward of `kernel run layer_norm`.
pub const LAYER_NORM: GradFn = |inp, attrs| {
    let y = layernorm::layer_norm_var(
        inp.get("layer_norm", "x")?,
        inp.vars.get("weight"),
        inp.vars.get("bias"),
        attrs.f32_or("eps", crate::ops::layernorm::DEFAULT_EPS)?,
    )?;
    Ok(vec![("y".into(), y)])
};

/// The backward of `kernel run sum`.
pub const SUM: GradFn = |inp, attrs| {
    let y = reduce::sum(
        inp.get("sum", "x")?,
        attrs.i64_or("axis", -1)? as isize,
        attrs.bool("keepdim")?,
    )?;
    Ok(vec![("y".into(), y)])
};

/// The backward of `kernel run mean`.
pub const MEAN: GradFn = |inp, attrs| {
    let y = reduce::mean(
        inp.get("mean", "x")?,
        attrs.i64_or("axis", -1)? as isize,
        attrs.bool("keepdim")?,
    )?;
    Ok(vec![("y".into(), y)])
};

/// The backward of `kernel run max`.
pub const MAX: GradFn = |inp, attrs| {
    let y = reduce::max(
        inp.get("max", "x")?,
        attrs.i64_or("axis", -1)? as isize,
        attrs.bool("keepdim")?,
    )?;
    Ok(vec![("y".into(), y)])
};

/// The backward of `kernel run cross_entropy`.
pub const CROSS_ENTROPY: GradFn = |inp, attrs| {
    let logits = inp.get("cross_entropy", "logits")?;
    let labels = &inp.get("cross_entropy", "labels")?.value;
    crate::ops::loss::check_labels_in_range(labels, *logits.value.shape().last().unwrap_or(&0))?;
    let mask = inp.vars.get("mask").map(|m| m.value.clone());
    let reduction = crate::ops::loss::Reduction::parse(attrs.str_or("reduction", "mean"))?;
    Ok(vec![(
        "loss".into(),
        loss::cross_entropy_reduced(logits, labels, mask.as_ref(), reduction)?,
    )])
};

/// The backward of `kernel run gather`.
pub const GATHER: GradFn = |inp, attrs| {
    let x = inp.get("gather", "x")?;
    let idx = &inp.get("gather", "indices")?.value;
    let axis = attrs.axis_or("gather", "axis", 0, x.shape())?;
    crate::ops::shape::checked_host_indices("gather", &x.value, axis, idx)?;
    Ok(vec![("y".into(), shape::gather(x, axis, idx)?)])
};

/// The backward of `kernel run gather_elements`.
pub const GATHER_ELEMENTS: GradFn = |inp, attrs| {
    let x = inp.get("gather_elements", "x")?;
    let idx = &inp.get("gather_elements", "index")?.value;
    let axis = attrs.axis_or("gather_elements", "axis", 0, x.shape())?;
    crate::ops::shape::checked_elements_index(x.shape(), axis, idx)?;
    Ok(vec![("y".into(), shape::gather_elements(x, axis, idx)?)])
};

/// The backward of `kernel run take_along_dim`.
pub const TAKE_ALONG_DIM: GradFn = |inp, attrs| {
    let x = inp.get("take_along_dim", "x")?;
    let idx = &inp.get("take_along_dim", "index")?.value;
    let axis = attrs.axis_or("take_along_dim", "axis", 0, x.shape())?;
    crate::ops::shape::checked_take_along_dim_index(x.shape(), axis, idx)?;
    Ok(vec![("y".into(), shape::take_along_dim(x, idx, axis)?)])
};

/// The backward of `kernel run embedding`.
pub const EMBEDDING: GradFn = |inp, _| {
    let idx = &inp.get("embedding", "indices")?.value;
    Ok(vec![(
        "y".into(),
        shape::embedding(inp.get("embedding", "table")?, idx)?,
    )])
};

/// The backward of `kernel run concat`.
pub const CONCAT: GradFn = |inp, attrs| {
    let mut xs = Vec::new();
    while let Some(v) = inp.vars.get(&format!("x{}", xs.len())) {
        xs.push(v);
    }
    if xs.is_empty() {
        inp.get("concat", "x0")?;
    }
    let axis = attrs.axis_or("concat", "axis", 0, xs[0].shape())?;
    Ok(vec![("y".into(), shape::concat(&xs, axis)?)])
};

/// The backward of `kernel run slice`.
pub const SLICE: GradFn = |inp, attrs| {
    let x = inp.get("slice", "x")?;
    let (axis, start, end, step) = crate::ops::shape::slice_attrs(x.shape(), attrs)?;
    Ok(vec![(
        "y".into(),
        shape::slice_step(x, axis, start, end, step)?,
    )])
};

/// The backward of `kernel run permute`.
pub const PERMUTE: GradFn = |inp, attrs| {
    let x = inp.get("permute", "x")?;
    let perm = attrs
        .axis_list("permute", "perm", x.shape())?
        .ok_or_else(|| shape_err("permute", "attribute perm is required"))?;
    Ok(vec![("y".into(), shape::permute(x, &perm)?)])
};

/// The backward of `kernel run transpose`.
pub const TRANSPOSE: GradFn = |inp, attrs| {
    let x = inp.get("transpose", "x")?;
    let d0 = attrs.axis_or("transpose", "dim0", 0, x.shape())?;
    let d1 = attrs.axis_or("transpose", "dim1", 1, x.shape())?;
    Ok(vec![("y".into(), shape::transpose(x, d0, d1)?)])
};

/// The backward of `kernel run repeat`.
pub const REPEAT: GradFn = |inp, attrs| {
    let reps = attrs
        .usize_list("repeats")?
        .ok_or_else(|| shape_err("repeat", "attribute repeats is required"))?;
    Ok(vec![(
        "y".into(),
        shape::repeat(inp.get("repeat", "x")?, &reps)?,
    )])
};

/// The backward of `kernel run lbs`.
pub const LBS: GradFn = lbs_with_grad;

/// The backward of `kernel run conv3d`.
pub const CONV3D: GradFn = |inp, attrs| {
    let y = crate::autograd::conv3d::conv3d_strided(
        inp.get("conv3d", "x")?,
        inp.get("conv3d", "weight")?,
        inp.vars.get("bias"),
        attrs.u32_or("padding", 0)? as usize,
        crate::ops::conv3d::stride_attr(attrs)?,
        attrs.bool("relu")?,
    )?;
    Ok(vec![("y".into(), y)])
};

/// The backward of `kernel run maxpool3d`.
pub const MAXPOOL3D: GradFn = |inp, _| {
    let x = inp.get("maxpool3d", "x")?;
    // The indices are an integer output: a constant of the tape.
    let (y, idx) = crate::autograd::conv3d::maxpool3d_with_indices(x)?;
    Ok(vec![
        ("y".into(), y),
        ("indices".into(), inp.tape.constant(idx)),
    ])
};

/// The backward of `kernel run gumbel_softmax`.
pub const GUMBEL_SOFTMAX: GradFn = |inp, attrs| {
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
};

/// The backward of `kernel run vq_nearest`.
pub const VQ_NEAREST: GradFn = |inp, _| {
    let x = inp.get("vq_nearest", "x")?;
    let c = inp.get("vq_nearest", "codebook")?;
    let dist = crate::autograd::vq::vq_distances(x, c)?;
    let idx = crate::ops::vq::argmin_rows(&dist.value)?;
    Ok(vec![
        ("indices".into(), inp.tape.constant(idx)),
        ("distances".into(), dist),
    ])
};

/// The noise input `noise` of a diffusion op as a tape variable, or the
/// generator's attributes.
fn tape_noise<'a>(inp: &'a VarInputs, attrs: &Attrs, op: &str) -> Result<TapeNoise<'a>> {
    let given = inp.vars.get("noise");
    match crate::ops::diffusion::given_or_generator(given.map(|v| &v.value), attrs, op)? {
        Noise::Given(_) => Ok(TapeNoise::Given(given.expect("given noise"))),
        Noise::Generator { seed, offset } => Ok(TapeNoise::Generator { seed, offset }),
    }
}

/// The backward of `kernel run q_sample`: x0 and a given noise are
/// differentiated, the timesteps are integers.
pub const Q_SAMPLE: GradFn = |inp, attrs| {
    let x0 = inp.get("q_sample", "x0")?;
    let t = &inp.get("q_sample", "t")?.value;
    let steps = attrs.u32_or("steps", 1000)? as usize;
    let table = crate::diffusion::NoiseSchedule::cosine(steps)?.q_table(x0.value.ctx())?;
    let noise = tape_noise(inp, attrs, "q_sample")?;
    Ok(vec![(
        "x_t".into(),
        diffusion::q_sample(x0, t, &table, noise)?,
    )])
};

/// The backward of `kernel run sampler_step`: x_t, x0, x0_uncond and a given
/// noise are differentiated.
pub const SAMPLER_STEP: GradFn = |inp, attrs| {
    let coefs = StepCoefs {
        c_x0: attrs.f32_or("c_x0", 1.0)?,
        c_xt: attrs.f32_or("c_xt", 0.0)?,
        sigma: attrs.f32_or("sigma", 0.0)?,
    };
    let guidance = attrs.f32_or("guidance", 1.0)?;
    let guided = inp.vars.get("x0_uncond").map(|u| (u, guidance));
    let noise = tape_noise(inp, attrs, "sampler_step")?;
    Ok(vec![(
        "x_prev".into(),
        diffusion::sampler_step(
            inp.get("sampler_step", "x_t")?,
            inp.get("sampler_step", "x0")?,
            guided,
            coefs,
            noise,
        )?,
    )])
};

/// `f` (a last-axis op) along `axis` on the tape: the axis is swapped to the
/// end and back.
fn along_axis(x: &Var, axis: usize, f: impl Fn(&Var) -> Result<Var>) -> Result<Var> {
    let last = x.shape().len().saturating_sub(1);
    if axis == last {
        return f(x);
    }
    shape::transpose(&f(&shape::transpose(x, axis, last)?)?, axis, last)
}

/// MANO skinning: pose, betas and trans are differentiated; the model arrays
/// (inputs named as in the MANO file) are constants.
fn lbs_with_grad(inp: &VarInputs, _: &Attrs) -> Result<Vec<(String, Var)>> {
    use crate::autograd::lbs::{keypoints21, mano_lbs, ManoGradModel};
    use crate::ops::lbs::{fingertips_from, model_from_inputs};
    let pose = inp.get("lbs", "pose")?;
    let ctx = pose.value.ctx().clone();
    let model = model_from_inputs(&ctx, |key| Ok(&inp.get("lbs", key)?.value))?;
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
