//! A bench for trying matmul kernels without rebuilding: it reads a WGSL file
//! written against `kernels/common/matmul_packed.wgsl`'s bindings (A
//! [M, K/4] and B [K, N/4] as vec4 rows, C [M, N]), runs it on packed random
//! operands, checks sampled outputs against a CPU dot product and prints
//! GFLOP/s.
//!
//! cargo run --release --example matmul_lab -- FILE ENTRY ROWS_PER_WG COLS_PER_WG M N K [unchecked]
//!
//! FILE may instead be `arith:ROWS:STEPS`: the lab writes the kernel itself,
//! a copy of `matmul_subgroup_32`'s loop (ROWS x 32 tile, STEPS rank-4
//! updates per accumulator per iteration) with every load hoisted out of it.
//! Its results are wrong by design (run it with `nocheck`); its time is that
//! of the arithmetic alone, the ceiling no kernel of that tile can beat on
//! the adapter (docs/performance.md, "Session 20").
//!
//! `unchecked` compiles without wgpu's shader bounds checks (every index in
//! the kernel must be in bounds by construction). `nocheck` skips the result
//! check (for layouts the lab does not pack, timed on its row-major data), and
//! `LAB_DUMP=1` prints the first 32 outputs (for probe kernels).

use std::time::Instant;

use latentact::runtime::Context;
use wgpu::util::DeviceExt;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 7 {
        return Err(
            "usage: matmul_lab FILE ENTRY ROWS_PER_WG COLS_PER_WG M N K [unchecked]".into(),
        );
    }
    let entry = args[1].as_str();
    let text = match args[0].strip_prefix("arith:") {
        Some(spec) => arithmetic_only_kernel(spec, entry)?,
        None => std::fs::read_to_string(&args[0])?,
    };
    let num = |i: usize| args[i].parse::<usize>();
    let (tile_m, tile_n, m, n, k) = (num(2)?, num(3)?, num(4)?, num(5)?, num(6)?);
    let unchecked = args.get(7).is_some_and(|a| a == "unchecked");
    assert!(k % 4 == 0 && n % 4 == 0, "K and N must be multiples of 4");
    let ctx = Context::new()?;
    let dev = &ctx.device;
    let source = latentact::runtime::wgsl::expand(&args[0], &text)?;

    let mut seed = 1u64;
    let mut rand = |len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect()
    };
    let (a, b) = (rand(m * k), rand(k * n));
    let params: [u32; 12] = [
        m as u32,
        n as u32,
        k as u32,
        0,
        0,
        0,
        0,
        0,
        (k / 4) as u32,
        (n / 4) as u32,
        0,
        0,
    ];
    let storage = |data: &[f32], extra: wgpu::BufferUsages| {
        dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE | extra,
        })
    };
    let uniform = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&params),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    // `ubo`: the operands may also be bound as uniform buffers (a kernel
    // that declares them `var<uniform>` with a fixed size).
    let operand_usage = if args.iter().any(|a| a == "ubo") {
        wgpu::BufferUsages::UNIFORM
    } else {
        wgpu::BufferUsages::empty()
    };
    let (ab, bb) = (storage(&a, operand_usage), storage(&b, operand_usage));
    let cb = storage(&vec![0.0; m * n], wgpu::BufferUsages::COPY_SRC);
    let bias = storage(&vec![0.0; n], wgpu::BufferUsages::empty());
    let desc = wgpu::ShaderModuleDescriptor {
        label: Some(entry),
        source: wgpu::ShaderSource::Wgsl(source),
    };
    let checks = if unchecked {
        wgpu::ShaderRuntimeChecks::unchecked()
    } else {
        wgpu::ShaderRuntimeChecks {
            force_loop_bounding: false,
            ..wgpu::ShaderRuntimeChecks::checked()
        }
    };
    // SAFETY: a lab tool; `unchecked` is the caller's promise.
    // A kernel that does not compile must say so, not time an empty pipeline.
    let scope = dev.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = unsafe { dev.create_shader_module_trusted(desc, checks) };
    let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: None,
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    });
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(format!("{entry}: {e}").into());
    }
    let texture = |data: &[f32], rows: usize, cols4: usize| {
        let t = dev.create_texture_with_data(
            &ctx.queue,
            &wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d {
                    width: cols4 as u32,
                    height: rows as u32,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(data),
        );
        t.create_view(&Default::default())
    };
    let textures = args.iter().any(|a| a == "texture");
    let (at, bt) = (texture(&a, m, k / 4), texture(&b, k, n / 4));
    let mut entries: Vec<wgpu::BindGroupEntry> = [&uniform, &ab, &bb, &cb, &bias]
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    if textures {
        entries[1].resource = wgpu::BindingResource::TextureView(&at);
        entries[2].resource = wgpu::BindingResource::TextureView(&bt);
    }
    let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    });
    let grid = [n.div_ceil(tile_n) as u32, m.div_ceil(tile_m) as u32, 1];
    let run = |times: usize| {
        let mut enc = dev.create_command_encoder(&Default::default());
        for _ in 0..times {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(grid[0], grid[1], grid[2]);
        }
        ctx.queue.submit([enc.finish()]);
        dev.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    };
    run(1);
    let staging = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (m * n * 4) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&cb, 0, &staging, 0, (m * n * 4) as u64);
    ctx.queue.submit([enc.finish()]);
    staging.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    dev.poll(wgpu::PollType::wait_indefinitely())?;
    let c: Vec<f32> = bytemuck::pod_collect_to_vec(&staging.slice(..).get_mapped_range()?[..]);
    if std::env::var_os("LAB_DUMP").is_some() {
        println!("c[..32] = {:?}", &c[..32.min(c.len())]);
    }
    let mut worst = 0.0f64;
    for s in 0..256 {
        let (i, j) = ((s * 7919) % m, (s * 104729) % n);
        let want: f64 = (0..k)
            .map(|t| a[i * k + t] as f64 * b[t * n + j] as f64)
            .sum();
        worst = worst.max((c[i * n + j] as f64 - want).abs());
    }
    let iters = ((1e9 / (2.0 * (m * n * k) as f64)) as usize).clamp(1, 50);
    let mut times = Vec::new();
    let cpu0 = cpu_seconds();
    for _ in 0..9 {
        let t = Instant::now();
        run(iters);
        times.push(t.elapsed().as_secs_f64() / iters as f64);
    }
    let cpu = (cpu_seconds() - cpu0) / (9 * iters) as f64;
    times.sort_by(f64::total_cmp);
    // The best of 9 batches: this machine is shared, and a busy moment
    // halves a figure; the median is printed beside it.
    let secs = times[0];
    println!(
        "{entry} {m}x{n}x{k}: best {:.3} ms (median {:.3}), {:.2} GFLOP/s, max |err| {worst:.2e}{}",
        secs * 1e3,
        times[4] * 1e3,
        2.0 * (m * n * k) as f64 / secs / 1e9,
        if unchecked { " (unchecked)" } else { "" }
    );
    // CPU time is steadier than wall time when the host is busy.
    println!(
        "  cpu {:.3} ms per run (all threads), {:.2} GFLOP per cpu-second",
        cpu * 1e3,
        2.0 * (m * n * k) as f64 / cpu / 1e9
    );
    if worst > 1e-3 * (k as f64).sqrt() && !args.iter().any(|a| a == "nocheck") {
        return Err(format!("wrong result: max |err| {worst}").into());
    }
    Ok(())
}

/// `ROWS:STEPS` -> the WGSL of an arithmetic-only copy of the subgroup tile:
/// the loads of one 4-k step happen once, before the loop, and every
/// iteration applies them STEPS times to each of the ROWS accumulators (so
/// STEPS > 1 amortises llvmpipe's per-iteration mask blend of each
/// accumulator over more arithmetic). The lane broadcasts stay in the loop.
fn arithmetic_only_kernel(spec: &str, entry: &str) -> Result<String, Box<dyn std::error::Error>> {
    let (rows, steps) = spec
        .split_once(':')
        .and_then(|(r, s)| Some((r.parse::<usize>().ok()?, s.parse::<usize>().ok()?)))
        .filter(|&(r, s)| r % 8 == 0 && (8..=64).contains(&r) && (1..=4).contains(&s))
        .ok_or_else(|| {
            format!("arith:{spec}: want arith:ROWS:STEPS, ROWS 8..64 a multiple of 8, STEPS 1..4")
        })?;
    let mut w =
        String::from("//! include common/matmul_packed.wgsl\n@compute @workgroup_size(8)\n");
    w += &format!(
        "fn {entry}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {{\n"
    );
    w += &format!("    let m0 = wid.y * {rows}u;\n    let batch = p.batch_base + wid.z;\n");
    w += "    let b_off = batch * p.b_batch + min(wid.x * 8u + lane, p.ldb4 - 1u);\n";
    for j in 0..rows / 8 {
        w += &format!(
            "    let a{j} = a[batch * p.a_batch + min(m0 + lane + {}u, p.m - 1u) * p.lda4];\n",
            8 * j
        );
    }
    for q in 0..4 {
        w += &format!("    let b{q} = b[b_off + {q}u * p.ldb4];\n");
    }
    w += &format!("    var acc: array<vec4<f32>, {rows}> = array<vec4<f32>, {rows}>();\n");
    w += &format!("    for (var k4 = 0u; k4 < p.kp / 4u; k4 += {steps}u) {{\n");
    for step in 0..steps {
        // Alternate the B order so no two updates are the same expression.
        let bs = if step % 2 == 0 {
            "b0, b1, b2, b3"
        } else {
            "b3, b2, b1, b0"
        };
        for i in 0..rows {
            w += &format!(
                "        acc[{i}] = rank4_update(acc[{i}], subgroupBroadcast(a{}, {}u), {bs});\n",
                i / 8,
                i % 8
            );
        }
    }
    w += "    }\n    let col = (wid.x * 8u + lane) * 4u;\n";
    // bias[0] * 0 keeps the bias binding in the layout the lab binds.
    w += &format!(
        "    for (var r = 0u; r < {rows}u; r++) {{\n        store_row(batch * p.c_batch, m0 + r, col, acc[r], vec4(bias[0] * 0.0));\n    }}\n}}\n"
    );
    Ok(w)
}

/// User + system seconds of this process, all threads (Linux; 0 elsewhere).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name's closing parenthesis: utime is the 12th, stime the 13th.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    (f[11] + f[12]) / 100.0
}
