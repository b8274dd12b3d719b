//! Embedding latentact in a host that owns the GPU (a game engine, a
//! renderer): the host creates its own wgpu device, hands it to
//! `Context::from_device`, has matmul, attention and MANO skinning record into
//! its own command encoder, submits that encoder itself and reads the results
//! back, checking them against the CPU reference crate. Exits nonzero on any
//! mismatch.
//!
//! cargo run --release --example embed
//! (`tests/embed_example.rs` runs it in `cargo test`.)

use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use latentact::ops::attention::attention;
use latentact::ops::lbs::{lbs, ManoModel, NUM_BETAS, POSE_DIM};
use latentact::ops::matmul::mm;
use latentact::runtime::REQUIRED_LIMITS;
use latentact::wgpu;
use latentact::{Context, ContextOptions, DType, Tensor};
use latentact_reference as reference;

#[allow(dead_code)] // the test includes this file and calls `run` itself
fn main() -> ExitCode {
    match run() {
        Ok(()) => {
            println!("embed: all results match the reference");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("embed: {e}");
            ExitCode::FAILURE
        }
    }
}

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// The host's side: its device, its buffers, its encoder, its submit.
pub fn run() -> Result<()> {
    // 1. The host's own device, with the limits latentact's kernels need and
    //    subgroups when the adapter has them (kernels use them if present).
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN | wgpu::Backends::METAL,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let adapter =
        pollster::block_on(instance.request_adapter(&Default::default())).map_err(|e| {
            format!("no adapter ({e}); on Debian/Ubuntu: apt-get install mesa-vulkan-drivers")
        })?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("host"),
        required_features: adapter.features() & wgpu::Features::SUBGROUP,
        required_limits: REQUIRED_LIMITS,
        ..Default::default()
    }))?;
    println!("embed: adapter {}", adapter.get_info().name);

    // 2. The host's error handler, chained behind latentact's.
    let host_errors = Arc::new(AtomicUsize::new(0));
    let counter = host_errors.clone();
    let options = ContextOptions {
        on_uncaptured_error: Some(Arc::new(move |e: &wgpu::Error| {
            eprintln!("host handler (expected, from the invalid buffer below): {e}");
            counter.fetch_add(1, Ordering::SeqCst);
        })),
        ..ContextOptions::default()
    };
    let ctx = Context::from_device(device.clone(), queue.clone(), adapter.get_info(), options)?;

    // 3. Inputs in the host's own buffers, wrapped without a copy. Odd shapes
    //    on purpose: 5x7 @ 7x3.
    let (m, k, n) = (5, 7, 3);
    let a = seeded(m * k, 1);
    let b = seeded(k * n, 2);
    let host_a = host_buffer(&device, &queue, &a);
    let host_b = host_buffer(&device, &queue, &b);
    let ta = Tensor::from_buffer(&ctx, host_a, &[m, k], DType::F32)?;
    let tb = Tensor::from_buffer(&ctx, host_b, &[k, n], DType::F32)?;

    let (bh, tq, tk, d) = (2, 5, 9, 8);
    let q = seeded(bh * tq * d, 3);
    let kk = seeded(bh * tk * d, 4);
    let v = seeded(bh * tk * d, 5);
    let tq_t = Tensor::from_slice(&ctx, &q, &[bh, tq, d])?;
    let tk_t = Tensor::from_slice(&ctx, &kk, &[bh, tk, d])?;
    let tv_t = Tensor::from_slice(&ctx, &v, &[bh, tk, d])?;

    let hand = latentact::mano::procedural::right_hand();
    let mano = ManoModel::new(&ctx, hand.arrays.clone())?;
    let batch = 3;
    let pose: Vec<f32> = seeded(batch * POSE_DIM, 6)
        .iter()
        .map(|x| x * 0.5)
        .collect();
    let betas = seeded(batch * NUM_BETAS, 7);
    let trans: Vec<f32> = seeded(batch * 3, 8).iter().map(|x| x * 0.1).collect();
    let pose_t = Tensor::from_slice(&ctx, &pose, &[batch, POSE_DIM])?;
    let betas_t = Tensor::from_slice(&ctx, &betas, &[batch, NUM_BETAS])?;
    let trans_t = Tensor::from_slice(&ctx, &trans, &[batch, 3])?;

    // 4. The ops record into the host's encoder; nothing is submitted yet.
    let mut encoder = device.create_command_encoder(&Default::default());
    let (c, att, skinned) = ctx.record_into(&mut encoder, || {
        let c = mm(&ta, &tb)?;
        let att = attention(&tq_t, &tk_t, &tv_t, None, None)?;
        let skinned = lbs(&mano, &pose_t, &betas_t, &trans_t)?;
        Ok((c, att, skinned))
    })?;

    // 5. The matmul result leaves latentact as a plain wgpu buffer; the host
    //    copies it into its staging buffer in the same encoder and submits.
    let c_buffer = c.into_buffer().map_err(|(_, e)| e)?;
    let bytes = (m * n * 4) as u64;
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("host staging"),
        size: bytes,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    encoder.copy_buffer_to_buffer(&c_buffer, 0, &staging, 0, bytes);
    queue.submit([encoder.finish()]);
    let got_c = map_read(&device, &staging)?;

    // 6. Check everything against the f64 CPU reference.
    let (want_c, _) =
        reference::matmul::matmul(&a, &[m, k], &b, &[k, n], false, false, None, "none");
    check("matmul", &got_c, &want_c, 1e-5, 1e-5)?;
    let shapes = reference::attention::Shapes {
        bh,
        tq,
        tk,
        d,
        dv: d,
    };
    let scale = 1.0 / (d as f64).sqrt();
    let (want_att, want_lse) = reference::attention::attention(&q, &kk, &v, None, &shapes, scale);
    // The other results come back through latentact's readback, after the
    // host's submit (ours queue behind it).
    check("attention", &att.out.to_vec()?, &want_att, 1e-5, 1e-4)?;
    check("attention lse", &att.lse.to_vec()?, &want_lse, 1e-5, 1e-4)?;
    let a = &hand.arrays;
    let model = reference::lbs::Model {
        v_template: &a.v_template,
        shapedirs: &a.shapedirs,
        posedirs: &a.posedirs,
        j_regressor: &a.j_regressor,
        weights: &a.weights,
        parents: &a.parents,
        num_betas: NUM_BETAS,
    };
    let (want_v, want_j) = reference::lbs::lbs(&model, &pose, &betas, &trans, batch);
    check(
        "MANO vertices",
        &skinned.vertices.to_vec()?,
        &want_v,
        1e-5,
        0.0,
    )?;
    check("MANO joints", &skinned.joints.to_vec()?, &want_j, 1e-5, 0.0)?;

    // 7. An error outside every scope reaches latentact's record (reported
    //    at its next submit) and the host's handler both.
    let _bad = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("invalid on purpose"),
        size: 16,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::MAP_WRITE,
        mapped_at_creation: false,
    });
    if ctx.sync().is_ok() || host_errors.load(Ordering::SeqCst) != 1 {
        return Err("an uncaptured error did not reach both handlers".into());
    }
    Ok(())
}

/// A host buffer holding `data`: STORAGE for latentact's kernels, COPY_DST
/// for the upload, COPY_SRC so latentact can read it back. Sized to whole
/// vec4s, as `Tensor::from_buffer` asks.
fn host_buffer(device: &wgpu::Device, queue: &wgpu::Queue, data: &[f32]) -> wgpu::Buffer {
    let size = (data.len() as u64 * 4).div_ceil(16) * 16;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("host input"),
        size,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    queue.write_buffer(&buffer, 0, bytemuck::cast_slice(data));
    buffer
}

fn map_read(device: &wgpu::Device, staging: &wgpu::Buffer) -> Result<Vec<f32>> {
    let (tx, rx) = std::sync::mpsc::channel();
    staging
        .slice(..)
        .map_async(wgpu::MapMode::Read, move |r| drop(tx.send(r)));
    device.poll(wgpu::PollType::wait_indefinitely())?;
    rx.recv()??;
    let view = staging.slice(..).get_mapped_range()?;
    Ok(bytemuck::pod_collect_to_vec(&view))
}

/// Deterministic values in [-1, 1), from the library's seeded generator.
fn seeded(n: usize, seed: u64) -> Vec<f32> {
    latentact::nn::HostRng::new(seed).uniform_vec(n, -1.0, 1.0)
}

/// |got - want| <= atol + rtol·|want| everywhere, else an error naming the worst.
fn check(what: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) -> Result<()> {
    if got.len() != want.len() {
        return Err(format!("{what}: {} values, reference has {}", got.len(), want.len()).into());
    }
    let worst = got
        .iter()
        .zip(want)
        .enumerate()
        .map(|(i, (g, w))| (i, (g - w).abs() - (atol + rtol * w.abs())))
        .fold((0, f32::NEG_INFINITY), |a, b| {
            if b.1 > a.1 || b.1.is_nan() {
                b
            } else {
                a
            }
        });
    if worst.1 > 0.0 || worst.1.is_nan() {
        let i = worst.0;
        return Err(format!("{what}: element {i} is {} , reference {}", got[i], want[i]).into());
    }
    println!("embed: {what} matches ({} values)", got.len());
    Ok(())
}
