//! `latentact kernel list|run`: one forward op on named tensors, for checking
//! a kernel against another framework.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context as _};
use clap::{Args, Subcommand};

use crate::op_table::{self, Backward};
use crate::ops::registry::{Attrs, Inputs};
use crate::runtime::Context;
use crate::tensor_io::{read_safetensors, write_safetensors, HostTensor};

#[derive(Subcommand, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum KernelCommand {
    /// List the ops `kernel run` knows, with their inputs and attributes.
    List,
    /// Run one op: read named inputs from a safetensors file, write the outputs to another.
    Run(RunArgs),
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Op name (see `latentact kernel list`).
    name: String,
    /// Input tensors by name (f32/f16/bf16/f64 become f32; integer types become u32).
    #[arg(long = "in", value_name = "IN.safetensors")]
    input: PathBuf,
    /// Where to write the output tensors (f32 / u32), atomically.
    #[arg(long = "out", value_name = "OUT.safetensors")]
    output: PathBuf,
    /// Gradients of the outputs, by output name: also run the backward and
    /// write the gradient of every float input as `grad.<input>` to --out.
    #[arg(long = "backward", value_name = "GRAD.safetensors")]
    backward: Option<PathBuf>,
    /// Any attribute as key=value (repeatable), e.g. --attr axis=1.
    #[arg(long = "attr", value_name = "K=V")]
    attrs: Vec<String>,
    /// Transpose the first matmul operand.
    #[arg(long)]
    trans_a: bool,
    /// Transpose the second matmul operand.
    #[arg(long)]
    trans_b: bool,
    /// Gumbel temperature.
    #[arg(long)]
    tau: Option<f32>,
    /// RNG seed.
    #[arg(long)]
    seed: Option<u32>,
    /// RNG counter offset.
    #[arg(long)]
    offset: Option<u32>,
    /// Axis for reductions, concat, gather, slice.
    #[arg(long, allow_hyphen_values = true)]
    axis: Option<i64>,
    /// Hard (one-hot) Gumbel-softmax.
    #[arg(long)]
    hard: bool,
    /// Elementwise op name (unary: relu, exp, ...; binary: add, mul, ...).
    #[arg(long)]
    op: Option<String>,
    /// Fused matmul epilogue: none, relu, gelu, sigmoid, tanh.
    #[arg(long)]
    activation: Option<String>,
    /// Force a kernel variant (e.g. naive, subgroup, tiled); default: chosen per adapter.
    #[arg(long)]
    variant: Option<String>,
}

impl RunArgs {
    fn attrs(&self) -> anyhow::Result<Attrs> {
        let mut a = Attrs::parse(&self.attrs).map_err(|e| anyhow::anyhow!(e))?;
        // The flags below have --attr twins; one value each.
        for k in [
            "trans_a",
            "trans_b",
            "hard",
            "tau",
            "seed",
            "offset",
            "axis",
            "op",
            "activation",
            "variant",
        ] {
            let flag = match k {
                "trans_a" => self.trans_a,
                "trans_b" => self.trans_b,
                "hard" => self.hard,
                "tau" => self.tau.is_some(),
                "seed" => self.seed.is_some(),
                "offset" => self.offset.is_some(),
                "axis" => self.axis.is_some(),
                "op" => self.op.is_some(),
                "activation" => self.activation.is_some(),
                _ => self.variant.is_some(),
            };
            if flag && a.0.contains_key(k) {
                bail!(
                    "{k} is given both as --attr {k}=.. and as --{}",
                    k.replace('_', "-")
                );
            }
        }
        if self.trans_a {
            a.set("trans_a", true);
        }
        if self.trans_b {
            a.set("trans_b", true);
        }
        if self.hard {
            a.set("hard", true);
        }
        if let Some(v) = self.tau {
            a.set("tau", v);
        }
        if let Some(v) = self.seed {
            a.set("seed", v);
        }
        if let Some(v) = self.offset {
            a.set("offset", v);
        }
        if let Some(v) = self.axis {
            a.set("axis", v);
        }
        if let Some(v) = &self.op {
            a.set("op", v);
        }
        if let Some(v) = &self.activation {
            a.set("activation", v);
        }
        if let Some(v) = &self.variant {
            a.set("variant", v);
        }
        Ok(a)
    }
}

pub fn run(cmd: KernelCommand) -> anyhow::Result<()> {
    match cmd {
        KernelCommand::List => {
            for op in op_table::all() {
                println!("{:<16} {}", op.name(), op.forward.about);
                if let Some(why) = op.why_no_backward() {
                    println!("{:<16} (no --backward: {why})", "");
                }
            }
            Ok(())
        }
        KernelCommand::Run(args) => run_one(&args),
    }
}

fn run_one(args: &RunArgs) -> anyhow::Result<()> {
    let Some(entry) = op_table::find(&args.name) else {
        let names: Vec<&str> = op_table::all().iter().map(|o| o.name()).collect();
        bail!(
            "unknown kernel {:?}; known: {}",
            args.name,
            names.join(", ")
        );
    };
    let attrs = args.attrs()?;
    let host = read_safetensors(&args.input)?;
    let ctx = Context::new()?;
    if let Some(grad_path) = &args.backward {
        return run_backward(args, entry.backward, &attrs, &host, &ctx, grad_path);
    }
    let op = entry.forward;
    let mut tensors = BTreeMap::new();
    for (name, t) in &host {
        tensors.insert(
            name.clone(),
            t.to_device(&ctx)
                .with_context(|| format!("uploading {name:?}"))?,
        );
    }
    let inputs = Inputs {
        ctx: ctx.clone(),
        tensors,
    };
    let outputs = (op.run)(&inputs, &attrs)
        .with_context(|| format!("kernel {} on {}", op.name, args.input.display()))?;
    check_unused(&attrs, op.name, op.about)?;
    let mut host_out = BTreeMap::new();
    for (name, t) in outputs {
        host_out.insert(name, HostTensor::from_device(&t)?);
    }
    write_safetensors(&args.output, &host_out)?;
    for (name, t) in &host_out {
        eprintln!("wrote {name} {:?}", t.shape());
    }
    Ok(())
}

/// An attribute the op never read is an error, not silently ignored.
fn check_unused(attrs: &Attrs, op: &str, about: &str) -> anyhow::Result<()> {
    let unused = attrs.unused();
    if !unused.is_empty() {
        bail!(
            "kernel {op} has no attribute {} (given but not used){}",
            unused.join(", "),
            if about.is_empty() {
                String::new()
            } else {
                format!("; {op}: {about}")
            }
        );
    }
    Ok(())
}

fn run_backward(
    args: &RunArgs,
    backward: Backward,
    attrs: &Attrs,
    host: &BTreeMap<String, HostTensor>,
    ctx: &std::sync::Arc<Context>,
    grad_path: &std::path::Path,
) -> anyhow::Result<()> {
    let run = match backward {
        Backward::Tape(run) => run,
        Backward::None(why) => bail!("kernel {} has no backward: {why}", args.name),
    };
    let tape = crate::autograd::Tape::new();
    let mut vars = BTreeMap::new();
    for (name, t) in host {
        let dev = t.to_device(ctx)?;
        let v = match t {
            HostTensor::F32 { .. } => tape.leaf(dev),
            HostTensor::U32 { .. } => tape.constant(dev),
        };
        vars.insert(name.clone(), v);
    }
    let inputs = crate::autograd::registry::VarInputs {
        tape: tape.clone(),
        vars,
    };
    let outputs = run(&inputs, attrs)
        .with_context(|| format!("kernel {} on {}", args.name, args.input.display()))?;
    check_unused(attrs, &args.name, "")?;
    let grads_in = read_safetensors(grad_path)?;
    let mut host_out = BTreeMap::new();
    // One backward per output gradient given, summed: the tape is single-use,
    // so outputs are joined through a weighted sum of all of them.
    let mut total: Option<crate::autograd::Var> = None;
    for (name, out) in &outputs {
        host_out.insert(name.clone(), HostTensor::from_device(&out.value)?);
        let Some(g) = grads_in.get(name) else {
            continue;
        };
        if out.value.dtype() == crate::runtime::DType::U32 {
            bail!(
                "{}: holds a gradient for {name:?}, an integer output of {} (indices), which has no gradient",
                grad_path.display(),
                args.name
            );
        }
        if g.shape() != out.shape() {
            bail!(
                "{}: gradient {name:?} has shape {:?}, the output has {:?}",
                grad_path.display(),
                g.shape(),
                out.shape()
            );
        }
        let g = tape.constant(g.to_device(ctx)?);
        let weighted =
            crate::autograd::reduce::sum_all(&crate::autograd::elementwise::mul(out, &g)?)?;
        total = Some(match total {
            None => weighted,
            Some(t) => crate::autograd::elementwise::add(&t, &weighted)?,
        });
    }
    let Some(total) = total else {
        let names: Vec<&String> = outputs.iter().map(|(n, _)| n).collect();
        bail!(
            "{}: holds no gradient for any output of {} (outputs: {names:?})",
            grad_path.display(),
            args.name
        );
    };
    let grads = tape.backward(&total)?;
    for (name, v) in &inputs.vars {
        if let Some(g) = grads.get(v) {
            host_out.insert(format!("grad.{name}"), HostTensor::from_device(g)?);
        }
    }
    write_safetensors(&args.output, &host_out)?;
    for (name, t) in &host_out {
        eprintln!("wrote {name} {:?}", t.shape());
    }
    Ok(())
}
