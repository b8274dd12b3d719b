//! Differentiable versions of the `kernel run` ops, for
//! `latentact kernel run NAME --backward GRAD.safetensors`: the op runs on a
//! tape with every float input as a leaf, the output gradients come from the
//! file, and the input gradients are written out as `grad.<input>`.

use std::collections::BTreeMap;

use crate::autograd::{elementwise as ag, loss, Tape, Var};
use crate::ops::elementwise::{Binary, Unary};
use crate::ops::registry::Attrs;
use crate::runtime::{shape_err, Result};

/// Named inputs of a differentiable run, as tape variables.
pub struct VarInputs {
    pub tape: Tape,
    pub vars: BTreeMap<String, Var>,
}

impl VarInputs {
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

pub struct GradOp {
    pub name: &'static str,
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
                let kind = attrs.str_or("kind", "mse");
                let l = match kind {
                    "l1" => loss::l1(x, target)?,
                    "smooth_l1" => loss::smooth_l1(x, target, attrs.f32_or("beta", 1.0)?)?,
                    "mse" => loss::mse(x, target)?,
                    "bce" => loss::bce_with_logits(x, target, attrs.f32_or("pos_weight", 1.0)?)?,
                    other => {
                        return Err(shape_err(
                            "loss",
                            format!("unknown kind {other:?} (l1, smooth_l1, mse, bce)"),
                        ))
                    }
                };
                Ok(vec![("loss".into(), l)])
            },
        },
    ];
    ops.sort_by_key(|o| o.name);
    ops
}

pub fn find(name: &str) -> Option<GradOp> {
    all().into_iter().find(|o| o.name == name)
}
