//! `latentact info`: which adapter we run on and what it offers.

use clap::Args;

use crate::runtime::Context;

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Print as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    let ctx = Context::new()?;
    let l = &ctx.limits;
    if args.json {
        let v = serde_json::json!({
            "adapter": ctx.info.name,
            "driver": ctx.info.driver,
            "driver_info": ctx.info.driver_info,
            "backend": format!("{:?}", ctx.info.backend),
            "device_type": format!("{:?}", ctx.info.device_type),
            "kind": format!("{:?}", ctx.kind),
            "subgroups": ctx.has_subgroups(),
            "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
            "max_compute_workgroup_size_x": l.max_compute_workgroup_size_x,
            "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
            "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
        });
        println!("{v}");
        return Ok(());
    }
    println!("adapter:      {}", ctx.info.name);
    println!("driver:       {} {}", ctx.info.driver, ctx.info.driver_info);
    println!(
        "backend:      {:?} ({:?})",
        ctx.info.backend, ctx.info.device_type
    );
    println!(
        "kernel kind:  {:?} (selects the per-adapter kernel variants)",
        ctx.kind
    );
    println!(
        "features:     subgroups={} f16={}",
        ctx.has_subgroups(),
        ctx.features.contains(wgpu::Features::SHADER_F16)
    );
    println!(
        "limits:       storage binding {} MiB, uniform binding {} KiB, workgroup {} invocations, \
         {} KiB shared",
        l.max_storage_buffer_binding_size >> 20,
        l.max_uniform_buffer_binding_size >> 10,
        l.max_compute_invocations_per_workgroup,
        l.max_compute_workgroup_storage_size >> 10
    );
    Ok(())
}
