//! The kernel-variant override (`ContextOptions::variants`, which the CLI
//! fills from `LATENTACT_VARIANT` and `bench --variant`): it parses and
//! errors as documented, a variant the adapter cannot run fails the context,
//! and forcing each supported variant of each family runs that variant (the
//! context records it) with results matching the reference.

mod common;

use std::sync::Arc;

use common::{assert_close, rand_vec};
use latentact::autograd::attention::attention_backward;
use latentact::autograd::conv3d::{conv3d_backward_input, conv3d_backward_weight};
use latentact::kernels::variant_families;
use latentact::ops::attention::attention;
use latentact::ops::conv3d::conv3d;
use latentact::ops::layernorm::layer_norm;
use latentact::ops::matmul::mm;
use latentact::ops::maxpool3d::maxpool3d;
use latentact::ops::reduce::sum;
use latentact::ops::softmax::softmax;
use latentact::ops::vq::vq_distances;
use latentact::runtime::{FamilyInfo, VariantOverrides};
use latentact::wgpu;
use latentact::{Context, ContextOptions, Error, Tensor};
use latentact_reference as reference;

fn family(name: &str) -> FamilyInfo {
    variant_families()
        .into_iter()
        .find(|f| f.name == name)
        .unwrap_or_else(|| panic!("no family {name}"))
}

/// A context of its own forcing `family=variant`.
fn forced(family: &str, variant: &str) -> Arc<Context> {
    let options = ContextOptions {
        variants: VariantOverrides::parse(&format!("{family}={variant}")).unwrap(),
        ..ContextOptions::from_env().unwrap()
    };
    Context::with_options(options).unwrap()
}

/// Runs `run` on a context forcing each variant of `name` this adapter
/// supports, checking that the family ran exactly that variant.
fn each_forced(name: &str, run: impl Fn(&Arc<Context>, &str)) {
    let info = family(name);
    let probe = common::ctx();
    let mut ran_any = false;
    for variant in (info.names)() {
        if (info.supported)(variant, &probe) != Some(true) {
            continue;
        }
        let ctx = forced(name, variant);
        let ((), ran) = ctx.record_variants(|| run(&ctx, variant));
        assert_eq!(
            ran.get(name),
            Some(&vec![variant.to_string()]),
            "{name}={variant}: ran {ran:?}"
        );
        ran_any = true;
    }
    assert!(ran_any, "{name}: no variant supported");
}

#[test]
fn override_parses_and_names_the_known_ones() {
    let o = VariantOverrides::parse("matmul=tiled, softmax=rows").unwrap();
    assert_eq!(o.get("matmul"), Some("tiled"));
    assert_eq!(o.get("softmax"), Some("rows"));
    assert_eq!(o.get("reduce"), None);
    assert_eq!(o.to_string(), "matmul=tiled,softmax=rows");
    assert!(VariantOverrides::parse("").unwrap().is_empty());

    let err = VariantOverrides::parse("matmul=fast").unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, Error::Variant(_)), "{msg}");
    assert!(
        msg.contains(
            "unknown matmul variant \"fast\" (known: naive, tiled, register, subgroup, blocked)"
        ),
        "{msg}"
    );
    let msg = VariantOverrides::parse("matmull=tiled")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("unknown kernel family \"matmull\""), "{msg}");
    for f in variant_families() {
        assert!(msg.contains(&format!("{f:?}")), "{msg} lacks {f:?}");
    }
    assert!(
        msg.contains("matmul=naive|tiled|register|subgroup"),
        "{msg}"
    );
    let msg = VariantOverrides::parse("matmul").unwrap_err().to_string();
    assert!(msg.contains("not family=variant"), "{msg}");
}

#[test]
fn every_family_names_its_variants_uniquely() {
    let families = variant_families();
    let mut seen = std::collections::HashSet::new();
    for f in &families {
        assert!(seen.insert(f.name), "family {} twice", f.name);
        let names = (f.names)();
        assert!(names.len() >= 2, "{}: {names:?}", f.name);
        let unique: std::collections::HashSet<_> = names.iter().collect();
        assert_eq!(unique.len(), names.len(), "{}: {names:?}", f.name);
        // Every name parses back through the override.
        for n in names {
            VariantOverrides::parse(&format!("{}={n}", f.name)).unwrap();
        }
    }
}

#[test]
fn a_variant_the_adapter_cannot_run_fails_the_context() {
    // A host device without Features::SUBGROUP: the subgroup kernels cannot run.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN | wgpu::Backends::METAL,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let adapter = pollster::block_on(instance.request_adapter(&Default::default())).unwrap();
    for spec in ["softmax=subgroup", "matmul=subgroup", "attention=subgroup"] {
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            required_limits: latentact::runtime::REQUIRED_LIMITS,
            ..Default::default()
        }))
        .unwrap();
        let options = ContextOptions {
            variants: VariantOverrides::parse(spec).unwrap(),
            ..ContextOptions::default()
        };
        let err = Context::from_device(device, queue, adapter.get_info(), options)
            .err()
            .expect("no subgroups: the forced variant cannot run");
        let msg = err.to_string();
        assert!(matches!(err, Error::Variant(_)), "{msg}");
        let family = spec.split('=').next().unwrap();
        assert!(
            msg.contains(&format!(
                "{family} variant subgroup is not supported on adapter"
            )),
            "{msg}"
        );
        assert!(msg.contains("supported: "), "{msg}");
    }
}

#[test]
fn forced_matmul_variants_match_the_reference() {
    let (m, k, n) = (37, 45, 29);
    let (a, b) = (rand_vec(m * k, 1), rand_vec(k * n, 2));
    let (want, _) = reference::matmul::matmul(&a, &[m, k], &b, &[k, n], false, false, None, "none");
    each_forced("matmul", |ctx, v| {
        let ta = Tensor::from_slice(ctx, &a, &[m, k]).unwrap();
        let tb = Tensor::from_slice(ctx, &b, &[k, n]).unwrap();
        let got = mm(&ta, &tb).unwrap().to_vec().unwrap();
        assert_close(&format!("matmul={v}"), &got, &want, 1e-4, 1e-4);
    });
}

#[test]
fn forced_row_variants_match_the_reference() {
    let (rows, n) = (6, 1030);
    let x = rand_vec(rows * n, 3);
    let (want_sum, _, _) = reference::reduce::reduce(&x, &[rows, n], 1, "sum");
    each_forced("reduce", |ctx, v| {
        let t = Tensor::from_slice(ctx, &x, &[rows, n]).unwrap();
        let got = sum(&t, -1, false).unwrap().to_vec().unwrap();
        assert_close(&format!("reduce={v}"), &got, &want_sum, 1e-3, 1e-4);
    });
    let want = reference::softmax::softmax(&x, n);
    each_forced("softmax", |ctx, v| {
        let t = Tensor::from_slice(ctx, &x, &[rows, n]).unwrap();
        let got = softmax(&t).unwrap().to_vec().unwrap();
        assert_close(&format!("softmax={v}"), &got, &want, 1e-6, 1e-4);
    });
    let (want, _, _) = reference::layernorm::layer_norm(&x, n, None, None, 1e-5);
    each_forced("layernorm", |ctx, v| {
        let t = Tensor::from_slice(ctx, &x, &[rows, n]).unwrap();
        let got = layer_norm(&t, None, None, 1e-5)
            .unwrap()
            .y
            .to_vec()
            .unwrap();
        assert_close(&format!("layernorm={v}"), &got, &want, 1e-4, 1e-4);
    });
}

#[test]
fn forced_attention_variants_match_the_reference() {
    let (tq, tk, d, dv) = (9, 17, 16, 8);
    let (q, k, v) = (
        rand_vec(tq * d, 4),
        rand_vec(tk * d, 5),
        rand_vec(tk * dv, 6),
    );
    let dout = rand_vec(tq * dv, 7);
    let scale = 1.0 / (d as f64).sqrt();
    let shapes = reference::attention::Shapes {
        bh: 1,
        tq,
        tk,
        d,
        dv,
    };
    let (want, _) = reference::attention::attention(&q, &k, &v, None, &shapes, scale);
    let upload = |ctx: &Arc<Context>| {
        (
            Tensor::from_slice(ctx, &q, &[1, tq, d]).unwrap(),
            Tensor::from_slice(ctx, &k, &[1, tk, d]).unwrap(),
            Tensor::from_slice(ctx, &v, &[1, tk, dv]).unwrap(),
        )
    };
    each_forced("attention", |ctx, name| {
        let (tq_, tk_, tv_) = upload(ctx);
        let got = attention(&tq_, &tk_, &tv_, None, None).unwrap();
        assert_close(
            &format!("attention={name}"),
            &got.out.to_vec().unwrap(),
            &want,
            1e-5,
            1e-4,
        );
    });
    let (want_dq, want_dk, want_dv) =
        reference::attention_backward::backward(&q, &k, &v, None, &dout, tq, tk, d, dv, scale);
    each_forced("attention_backward", |ctx, name| {
        let (tq_, tk_, tv_) = upload(ctx);
        let fwd = attention(&tq_, &tk_, &tv_, None, None).unwrap();
        let tdo = Tensor::from_slice(ctx, &dout, &[1, tq, dv]).unwrap();
        let g = attention_backward(
            &tq_,
            &tk_,
            &tv_,
            None,
            scale as f32,
            &fwd.out,
            &fwd.lse,
            &tdo,
        )
        .unwrap();
        let what = format!("attention_backward={name}");
        assert_close(
            &format!("{what} dq"),
            &g.dq.to_vec().unwrap(),
            &want_dq,
            1e-5,
            1e-4,
        );
        assert_close(
            &format!("{what} dk"),
            &g.dk.to_vec().unwrap(),
            &want_dk,
            1e-5,
            1e-4,
        );
        assert_close(
            &format!("{what} dv"),
            &g.dv.to_vec().unwrap(),
            &want_dv,
            1e-5,
            1e-4,
        );
    });
}

#[test]
fn forced_conv3d_variants_match_the_reference() {
    // One input channel, 3x3x3, widths multiples of 4: every forward variant fits.
    let (xs, ws) = ([2, 1, 8, 8, 8], [4, 1, 3, 3, 3]);
    let x = rand_vec(xs.iter().product(), 8);
    let w = rand_vec(ws.iter().product(), 9);
    let b = rand_vec(4, 10);
    let (want, ys) = reference::conv3d::conv3d(&x, xs, &w, ws, Some(&b), 1, true);
    each_forced("conv3d", |ctx, v| {
        let tx = Tensor::from_slice(ctx, &x, &xs).unwrap();
        let tw = Tensor::from_slice(ctx, &w, &ws).unwrap();
        let tb = Tensor::from_slice(ctx, &b, &[4]).unwrap();
        let y = conv3d(&tx, &tw, Some(&tb), 1, true).unwrap();
        assert_eq!(y.shape(), &ys[..]);
        assert_close(
            &format!("conv3d={v}"),
            &y.to_vec().unwrap(),
            &want,
            1e-4,
            1e-4,
        );
    });
    // Two input channels, padding 1, widths multiples of 4: every backward variant fits.
    let (xs, ws, ys) = ([2, 2, 8, 8, 8], [4, 2, 3, 3, 3], [2, 4, 8, 8, 8]);
    let x = rand_vec(xs.iter().product(), 11);
    let w = rand_vec(ws.iter().product(), 12);
    let dy = rand_vec(ys.iter().product(), 13);
    let (want_dx, want_dw, want_db) =
        reference::conv3d_backward::conv3d_backward(&x, xs, &w, ws, &dy, 1);
    each_forced("conv3d_backward_dx", |ctx, v| {
        let tw = Tensor::from_slice(ctx, &w, &ws).unwrap();
        let tdy = Tensor::from_slice(ctx, &dy, &ys).unwrap();
        let dx = conv3d_backward_input(&tdy, &tw, &xs, 1).unwrap();
        assert_close(
            &format!("conv3d_backward_dx={v}"),
            &dx.to_vec().unwrap(),
            &want_dx,
            1e-4,
            1e-4,
        );
    });
    each_forced("conv3d_backward_dw", |ctx, v| {
        let tx = Tensor::from_slice(ctx, &x, &xs).unwrap();
        let tdy = Tensor::from_slice(ctx, &dy, &ys).unwrap();
        let (dw, db) = conv3d_backward_weight(&tx, &tdy, &ws, 1).unwrap();
        let what = format!("conv3d_backward_dw={v}");
        assert_close(
            &format!("{what} dw"),
            &dw.to_vec().unwrap(),
            &want_dw,
            1e-3,
            1e-4,
        );
        assert_close(
            &format!("{what} db"),
            &db.to_vec().unwrap(),
            &want_db,
            1e-3,
            1e-4,
        );
    });
}

#[test]
fn forced_maxpool_and_vq_variants_match_the_reference() {
    // Width 16: every maxpool3d variant computes it (row16 needs exactly 16).
    let xs = [1, 2, 4, 4, 16];
    let x = rand_vec(xs.iter().product(), 14);
    let (want, want_idx, _) = reference::maxpool3d::maxpool3d(&x, xs);
    each_forced("maxpool3d", |ctx, v| {
        let out = maxpool3d(&Tensor::from_slice(ctx, &x, &xs).unwrap()).unwrap();
        assert_eq!(out.values.to_vec().unwrap(), want, "maxpool3d={v}");
        assert_eq!(out.indices.to_vec_u32().unwrap(), want_idx, "maxpool3d={v}");
    });
    let (n, k, d) = (20, 10, 16);
    let (xv, c) = (rand_vec(n * d, 15), rand_vec(k * d, 16));
    let want: Vec<f32> = reference::vq::sq_distances(&xv, n, d, &c, k)
        .iter()
        .map(|&v| v as f32)
        .collect();
    each_forced("vq", |ctx, v| {
        let tx = Tensor::from_slice(ctx, &xv, &[n, d]).unwrap();
        let tc = Tensor::from_slice(ctx, &c, &[k, d]).unwrap();
        let got = vq_distances(&tx, &tc).unwrap().to_vec().unwrap();
        assert_close(&format!("vq={v}"), &got, &want, 1e-4, 1e-4);
    });
}

#[test]
fn a_forced_variant_leaves_shapes_it_cannot_compute_to_the_automatic_pick() {
    // reduce=rows on a strided axis: only the lanes kernel reduces it.
    let ctx = forced("reduce", "rows");
    let x = rand_vec(4 * 6, 17);
    let (want, _, _) = reference::reduce::reduce(&x, &[4, 6], 0, "sum");
    let (got, ran) = ctx.record_variants(|| {
        let t = Tensor::from_slice(&ctx, &x, &[4, 6]).unwrap();
        sum(&t, 0, false).unwrap().to_vec().unwrap()
    });
    assert_close("reduce=rows axis 0", &got, &want, 1e-5, 1e-5);
    assert_eq!(ran.get("reduce"), Some(&vec!["lanes".to_string()]));
}
