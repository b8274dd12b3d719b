//! The embedding API on a device the test creates itself, as a host would:
//! `Context::from_device` (limits, kind override), `record_into` (ops land in
//! the host's encoder, nothing submits inside, buffers it uses are not
//! recycled), and `Tensor::from_buffer` / `into_buffer`.

use std::sync::Arc;

use latentact::ops::elementwise::add;
use latentact::runtime::{AdapterKind, REQUIRED_LIMITS};
use latentact::wgpu;
use latentact::{Context, ContextOptions, DType, Error, Tensor};

fn host_device(limits: wgpu::Limits) -> (wgpu::Device, wgpu::Queue, wgpu::AdapterInfo) {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN | wgpu::Backends::METAL,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
        .expect("a Vulkan adapter (install mesa-vulkan-drivers)");
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_limits: limits,
        ..Default::default()
    }))
    .unwrap();
    (device, queue, adapter.get_info())
}

fn host_context() -> (Arc<Context>, wgpu::Device, wgpu::Queue) {
    let (device, queue, info) = host_device(REQUIRED_LIMITS);
    let ctx = Context::from_device(
        device.clone(),
        queue.clone(),
        info,
        ContextOptions::default(),
    )
    .unwrap();
    (ctx, device, queue)
}

#[test]
fn from_device_names_the_limit_that_is_too_low() {
    let (device, queue, info) = host_device(wgpu::Limits::downlevel_defaults());
    let err = Context::from_device(device, queue, info, ContextOptions::default())
        .err()
        .expect("4 storage buffers per stage are too few");
    let msg = err.to_string();
    assert!(matches!(err, Error::DeviceLimits(_)), "{msg}");
    assert!(
        msg.contains("max_storage_buffers_per_shader_stage is 4, kernels need 9"),
        "{msg}"
    );
}

#[test]
fn from_device_takes_the_device_as_it_is_and_the_kind_override() {
    let (device, queue, info) = host_device(REQUIRED_LIMITS);
    let options = ContextOptions {
        kind: Some(AdapterKind::Gpu),
        ..ContextOptions::default()
    };
    let ctx = Context::from_device(device.clone(), queue, info, options).unwrap();
    assert_eq!(ctx.kind, AdapterKind::Gpu);
    assert_eq!(ctx.limits, device.limits());
    // The device was made without SUBGROUP: the kernels must not assume it.
    assert!(!ctx.has_subgroups());
    let a = Tensor::from_slice(&ctx, &[1.0, 2.0, 3.0], &[3]).unwrap();
    assert_eq!(add(&a, &a).unwrap().to_vec().unwrap(), [2.0, 4.0, 6.0]);
}

#[test]
fn record_into_leaves_the_work_to_the_host_submit() {
    let (ctx, device, queue) = host_context();
    let a = Tensor::from_slice(&ctx, &[1.0, 2.0, 3.0, 4.0], &[4]).unwrap();
    let mut encoder = device.create_command_encoder(&Default::default());
    let sum = ctx
        .record_into(&mut encoder, || {
            let sum = add(&a, &a)?;
            // Anything that must submit is refused while recording.
            let err = sum.to_vec().unwrap_err();
            assert!(matches!(err, Error::Recording { .. }), "{err}");
            assert!(matches!(ctx.sync(), Err(Error::Recording { .. })));
            Ok(sum)
        })
        .unwrap();
    // Not submitted yet: the fresh output buffer still holds wgpu's zeros.
    assert_eq!(sum.to_vec().unwrap(), [0.0; 4]);
    queue.submit([encoder.finish()]);
    assert_eq!(sum.to_vec().unwrap(), [2.0, 4.0, 6.0, 8.0]);
    // Outside record_into the context submits on its own again.
    assert_eq!(
        add(&sum, &a).unwrap().to_vec().unwrap(),
        [3.0, 6.0, 9.0, 12.0]
    );
}

#[test]
fn buffers_used_in_a_host_encoder_are_not_recycled() {
    let (ctx, device, queue) = host_context();
    let a = Tensor::from_slice(&ctx, &[1.0; 64], &[64]).unwrap();
    let mut encoder = device.create_command_encoder(&Default::default());
    let kept = ctx
        .record_into(&mut encoder, || {
            let tmp = add(&a, &a)?; // dropped before the host submits
            add(&tmp, &a)
        })
        .unwrap();
    let before = ctx.pool_stats();
    // Same size class as `tmp`: it must get a new buffer, not tmp's, which
    // the host's unsubmitted commands still read.
    let other = add(&a, &a).unwrap();
    assert_eq!(ctx.pool_stats().allocated, before.allocated + 1);
    assert_eq!(ctx.pool_stats().reused, before.reused);
    queue.submit([encoder.finish()]);
    assert_eq!(kept.to_vec().unwrap(), [3.0; 64]);
    assert_eq!(other.to_vec().unwrap(), [2.0; 64]);
}

#[test]
fn record_into_does_not_nest() {
    let (ctx, device, _queue) = host_context();
    let mut outer = device.create_command_encoder(&Default::default());
    let mut inner = device.create_command_encoder(&Default::default());
    let err = ctx
        .record_into(&mut outer, || ctx.record_into(&mut inner, || Ok(())))
        .unwrap_err();
    assert!(err.to_string().contains("does not nest"), "{err}");
}

#[test]
fn tensors_wrap_host_buffers_and_hand_out_their_own() {
    let (ctx, device, queue) = host_context();
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
    let buffer = |size, usage| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size,
            usage,
            mapped_at_creation: false,
        })
    };

    let err = Tensor::from_buffer(
        &ctx,
        buffer(16, wgpu::BufferUsages::COPY_DST),
        &[4],
        DType::F32,
    )
    .unwrap_err();
    assert!(err.to_string().contains("lacks STORAGE"), "{err}");
    // 5 floats = 20 bytes, rounded up to whole vec4s: 32.
    let err = Tensor::from_buffer(&ctx, buffer(20, usage), &[5], DType::F32).unwrap_err();
    assert!(err.to_string().contains("at least 32 bytes"), "{err}");

    // No COPY_SRC: ops work, readback names the missing usage.
    let host = buffer(32, usage);
    queue.write_buffer(
        &host,
        0,
        bytemuck::cast_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0]),
    );
    let t = Tensor::from_buffer(&ctx, host, &[5], DType::F32).unwrap();
    let err = t.to_vec().unwrap_err();
    assert!(err.to_string().contains("lacks COPY_SRC"), "{err}");
    let doubled = add(&t, &t).unwrap();
    assert_eq!(doubled.to_vec().unwrap(), [2.0, 4.0, 6.0, 8.0, 10.0]);

    // A view shares the buffer, so it cannot leave; alone it can.
    let view = doubled.reshape(&[1, 5]).unwrap();
    let (doubled, err) = doubled.into_buffer().unwrap_err();
    assert!(err.to_string().contains("share its buffer"), "{err}");
    drop(view);
    let out = doubled.into_buffer().unwrap();
    assert!(out
        .usage()
        .contains(wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC));
    // The host reads it through a tensor of its own making again.
    let back = Tensor::from_buffer(&ctx, out, &[5], DType::F32).unwrap();
    assert_eq!(back.to_vec().unwrap(), [2.0, 4.0, 6.0, 8.0, 10.0]);
}

#[test]
fn async_readback_gives_what_the_blocking_one_gives() {
    let ctx = Context::shared().unwrap();
    let a = Tensor::from_slice(&ctx, &[1.0, -2.5, 3.25, 7.0, 0.5], &[5]).unwrap();
    let sum = add(&a, &a).unwrap();
    let before = ctx.readbacks();
    let got = pollster::block_on(sum.to_vec_async()).unwrap();
    assert_eq!(got, sum.to_vec().unwrap());
    assert_eq!(got, [2.0, -5.0, 6.5, 14.0, 1.0]);
    assert_eq!(ctx.readbacks(), before + 2);
    let ids = Tensor::from_u32(&ctx, &[4, 0, 9], &[3]).unwrap();
    assert_eq!(
        pollster::block_on(ids.to_vec_u32_async()).unwrap(),
        [4, 0, 9]
    );
    let err = pollster::block_on(ids.to_vec_async())
        .unwrap_err()
        .to_string();
    assert!(err.contains("is U32, not f32"), "{err}");
}
