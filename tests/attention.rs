//! Fused attention against the reference (full score matrix in f64): every
//! kernel variant at awkward shapes (Tq or Tk = 1, T = 7, 30, 33, 130;
//! d = 1, 7, 33, 64, 128, 200, 256, 509, 512; dv != d), scale override,
//! causal and random masks of each supported shape, fully masked rows, and
//! the error cases. Head dims are uniforms, so each variant compiles two
//! pipelines (vec4-aligned rows or not) whatever the shapes.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::attention::{
    attention, attention_config, attention_with, AttentionConfig, AttentionVariant,
};
use latentact::Tensor;
use latentact_reference::attention::{self as reference, Shapes};

// Outputs are convex combinations of V rows in [-1, 1); lse is O(1..10).
// Both are f32 dot products of up to 128 terms and sums of up to 130 exps.
const ATOL: f32 = 1e-4;
const RTOL: f32 = 1e-4;

fn variants() -> Vec<AttentionVariant> {
    AttentionVariant::available(&ctx())
}

struct Case<'a> {
    lead: &'a [usize],
    tq: usize,
    tk: usize,
    d: usize,
    dv: usize,
    /// The mask data and its shape.
    mask: Option<(Vec<f32>, Vec<usize>)>,
    scale: Option<f32>,
    /// Multiplies q and k (larger scores).
    gain: f32,
}

impl Case<'_> {
    fn new(lead: &[usize], tq: usize, tk: usize, d: usize, dv: usize) -> Case<'_> {
        Case {
            lead,
            tq,
            tk,
            d,
            dv,
            mask: None,
            scale: None,
            gain: 1.0,
        }
    }
}

fn check(case: &Case, variant: Option<AttentionVariant>) {
    check_config(case, variant, None);
}

fn check_config(case: &Case, variant: Option<AttentionVariant>, fixed_dims: Option<bool>) {
    let ctx = ctx();
    let bh: usize = case.lead.iter().product();
    let shape = |t: usize, d: usize| {
        let mut s = case.lead.to_vec();
        s.extend([t, d]);
        s
    };
    let seed = (case.tq * 1000 + case.tk * 10 + case.d) as u64;
    let gain = |x: Vec<f32>| -> Vec<f32> { x.iter().map(|v| v * case.gain).collect() };
    let q = gain(rand_vec(bh * case.tq * case.d, seed));
    let k = gain(rand_vec(bh * case.tk * case.d, seed + 1));
    let v = rand_vec(bh * case.tk * case.dv, seed + 2);
    let tq_ = Tensor::from_slice(&ctx, &q, &shape(case.tq, case.d)).unwrap();
    let tk_ = Tensor::from_slice(&ctx, &k, &shape(case.tk, case.d)).unwrap();
    let tv_ = Tensor::from_slice(&ctx, &v, &shape(case.tk, case.dv)).unwrap();
    let tmask = case
        .mask
        .as_ref()
        .map(|(m, s)| Tensor::from_slice(&ctx, m, s).unwrap());
    let what = format!(
        "lead {:?} tq {} tk {} d {} dv {} mask {:?} scale {:?} gain {} {variant:?} fixed dims {fixed_dims:?}",
        case.lead,
        case.tq,
        case.tk,
        case.d,
        case.dv,
        case.mask.as_ref().map(|m| &m.1),
        case.scale,
        case.gain
    );
    let config = AttentionConfig {
        variant,
        fixed_dims,
    };
    let got = attention_config(&tq_, &tk_, &tv_, tmask.as_ref(), case.scale, config)
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(got.out.shape(), &shape(case.tq, case.dv)[..], "{what}");
    assert_eq!(
        got.lse.shape(),
        &shape(case.tq, case.dv)[..case.lead.len() + 1]
    );
    let shapes = Shapes {
        bh,
        tq: case.tq,
        tk: case.tk,
        d: case.d,
        dv: case.dv,
    };
    let mask = case
        .mask
        .as_ref()
        .map(|(m, _)| (&m[..], m.len() / (case.tq * case.tk)));
    let scale = case
        .scale
        .map_or(1.0 / (case.d as f64).sqrt(), |s| s as f64);
    let (want_out, want_lse) = reference::attention(&q, &k, &v, mask, &shapes, scale);
    assert_close(
        &format!("out {what}"),
        &got.out.to_vec().unwrap(),
        &want_out,
        ATOL,
        RTOL,
    );
    assert_close(
        &format!("lse {what}"),
        &got.lse.to_vec().unwrap(),
        &want_lse,
        ATOL,
        RTOL,
    );
}

fn check_all(case: &Case) {
    check(case, None);
    for v in variants() {
        check(case, Some(v));
    }
}

/// The adapter's default variant only (more pipelines to compile cost
/// ~1-5 s each on a cold lavapipe shader cache).
fn check_default(case: &Case) {
    check(case, None);
}

#[test]
fn awkward_shapes_every_variant() {
    // Every variant at unaligned d, dv != d and the largest d; the default
    // variant at the rest.
    for (lead, tq, tk, d, dv) in [
        (&[2usize][..], 1, 7, 7, 7),
        (&[2, 3], 17, 9, 7, 33),
        (&[2], 130, 33, 128, 128),
        (&[2], 9, 17, 512, 512),
        (&[3], 33, 7, 200, 256),
    ] {
        check_all(&Case::new(lead, tq, tk, d, dv));
    }
    for (lead, tq, tk, d, dv) in [
        (&[1usize][..], 1, 1, 1, 1),
        (&[3], 7, 1, 64, 64),
        (&[2], 30, 30, 64, 64),
        (&[1], 33, 130, 33, 7),
        (&[], 5, 6, 7, 7),
        (&[1], 5, 30, 256, 200),
        (&[2], 3, 9, 509, 130),
        (&[1], 2, 3, 512, 1),
    ] {
        check_default(&Case::new(lead, tq, tk, d, dv));
    }
}

#[test]
fn head_dims_as_pipeline_constants() {
    // The GPUs' specialised pipelines (loops of constant length), forced
    // here at small dims so that lavapipe compiles them quickly: v1 with
    // unaligned rows, v2 (the GPU variant) with both.
    for (variant, lead, tq, tk, d, dv) in [
        (AttentionVariant::Lanes, &[2usize][..], 9, 17, 7, 5),
        (AttentionVariant::Tiled, &[2], 9, 17, 7, 5),
        (AttentionVariant::Tiled, &[3], 5, 30, 8, 12),
    ] {
        let mut case = Case::new(lead, tq, tk, d, dv);
        case.mask = Some((rand_vec(tq * tk, 5), vec![tq, tk]));
        check_config(&case, Some(variant), Some(true));
    }
}

#[test]
fn scale_override_and_large_scores() {
    let mut case = Case::new(&[2], 9, 30, 7, 33);
    case.scale = Some(0.7);
    check_all(&case);
    // Scores of order +-50 and beyond (exp overflows f32 past 88): only
    // the running max keeps the exps finite.
    case.gain = 12.0;
    case.scale = None;
    check_all(&case);
}

fn causal(t: usize, masked: f32) -> Vec<f32> {
    (0..t * t)
        .map(|e| if e % t > e / t { masked } else { 0.0 })
        .collect()
}

#[test]
fn causal_masks_with_minus_inf_and_large_negatives() {
    for t in [7, 33] {
        for masked in [f32::NEG_INFINITY, -1e9, f32::MIN] {
            let mut case = Case::new(&[2], t, t, 7, 7);
            case.mask = Some((causal(t, masked), vec![t, t]));
            check_all(&case);
        }
    }
}

#[test]
fn mask_shapes_per_batch_and_per_head() {
    let (b, h, tq, tk) = (2, 3, 7, 30);
    let lead = [b, h];
    let mut case = Case::new(&lead, tq, tk, 7, 7);
    // Random additive biases plus some keys masked out.
    let mut per_batch: Vec<f32> = rand_vec(b * tq * tk, 40).iter().map(|v| 3.0 * v).collect();
    for (e, m) in per_batch.iter_mut().enumerate() {
        if e % 7 == 3 {
            *m = f32::NEG_INFINITY;
        }
    }
    for shape in [vec![b, tq, tk], vec![b, 1, tq, tk], vec![1, tq, tk]] {
        let n = shape.iter().product();
        case.mask = Some((per_batch[..n].to_vec(), shape));
        check_all(&case);
    }
    case.mask = Some((rand_vec(b * h * tq * tk, 41), vec![b, h, tq, tk]));
    check_all(&case);
}

#[test]
fn fully_masked_rows() {
    let ctx = ctx();
    let (tq, tk, d) = (5, 9, 7);
    let q = Tensor::from_slice(&ctx, &rand_vec(tq * d, 1), &[tq, d]).unwrap();
    let k = Tensor::from_slice(&ctx, &rand_vec(tk * d, 2), &[tk, d]).unwrap();
    let vdata = rand_vec(tk * d, 3);
    let v = Tensor::from_slice(&ctx, &vdata, &[tk, d]).unwrap();
    let mean_v: Vec<f32> = (0..d)
        .map(|c| (0..tk).map(|j| vdata[j * d + c]).sum::<f32>() / tk as f32)
        .collect();
    // Rows 1 and 3 fully masked: with -inf, with f32::MIN (PyTorch's
    // finfo.min idiom) and with -1e30. The other rows keep two keys.
    for masked in [f32::NEG_INFINITY, f32::MIN, -1e30] {
        let mut m = vec![masked; tq * tk];
        for row in [0, 2, 4] {
            m[row * tk + row] = 0.0;
            m[row * tk + 8] = 0.5;
        }
        let mask = Tensor::from_slice(&ctx, &m, &[tq, tk]).unwrap();
        for variant in variants() {
            let r = attention_with(&q, &k, &v, Some(&mask), None, Some(variant)).unwrap();
            let (out, lse) = (r.out.to_vec().unwrap(), r.lse.to_vec().unwrap());
            let what = format!("masked with {masked} {variant:?}");
            for row in [1, 3] {
                let dead = &out[row * d..(row + 1) * d];
                if masked == f32::NEG_INFINITY {
                    // No distribution: zero output, lse = +inf.
                    assert!(dead.iter().all(|&x| x == 0.0), "{what}: {dead:?}");
                    assert_eq!(lse[row], f32::INFINITY, "{what}");
                } else {
                    // A finite mask shifts every score alike: uniform weights.
                    assert_close(&what, dead, &mean_v, ATOL, RTOL);
                    assert!(lse[row] < -1e29, "{what}: lse {}", lse[row]);
                }
            }
            let shapes = Shapes {
                bh: 1,
                tq,
                tk,
                d,
                dv: d,
            };
            let (qd, kd) = (q.to_vec().unwrap(), k.to_vec().unwrap());
            let (want, want_lse) =
                reference::attention(&qd, &kd, &vdata, Some((&m, 1)), &shapes, 1.0 / 7f64.sqrt());
            for row in [0, 2, 4] {
                let span = row * d..(row + 1) * d;
                assert_close(&what, &out[span.clone()], &want[span], ATOL, RTOL);
                assert_close(
                    &what,
                    &lse[row..row + 1],
                    &want_lse[row..row + 1],
                    ATOL,
                    RTOL,
                );
            }
        }
    }
}

#[test]
fn many_slices_use_the_2d_grid() {
    // 70000 (batch, head) slices of one query: more workgroups than one
    // grid dimension holds.
    check(&Case::new(&[70000], 1, 2, 1, 1), None);
}

#[test]
fn errors_name_the_shapes() {
    let ctx = ctx();
    let q = Tensor::zeros(&ctx, &[2, 5, 8]);
    let k = Tensor::zeros(&ctx, &[2, 6, 8]);
    let v = Tensor::zeros(&ctx, &[2, 6, 8]);
    let err = |r: latentact::Result<_>| r.err().expect("an error").to_string();
    let e = err(attention(
        &q,
        &Tensor::zeros(&ctx, &[2, 6, 4]),
        &v,
        None,
        None,
    ));
    assert!(e.contains("[2, 6, 4]") && e.contains("head dim"), "{e}");
    let e = err(attention(
        &q,
        &k,
        &Tensor::zeros(&ctx, &[2, 7, 8]),
        None,
        None,
    ));
    assert!(e.contains("keys"), "{e}");
    let e = err(attention(
        &q,
        &Tensor::zeros(&ctx, &[3, 6, 8]),
        &v,
        None,
        None,
    ));
    assert!(e.contains("leading axes"), "{e}");
    let e = err(attention(
        &q,
        &k,
        &v,
        Some(&Tensor::zeros(&ctx, &[6, 5])),
        None,
    ));
    assert!(e.contains("mask [6, 5]") && e.contains("[5, 6]"), "{e}");
    let e = err(attention(
        &q,
        &k,
        &v,
        Some(&Tensor::zeros(&ctx, &[3, 5, 6])),
        None,
    ));
    assert!(e.contains("mask [3, 5, 6]") && e.contains("prefix"), "{e}");
    let big = Tensor::zeros(&ctx, &[1, 2, 513]);
    let e = err(attention(&big, &big, &big, None, None));
    assert!(e.contains("513") && e.contains("512"), "{e}");
    let e = err(attention(
        &q,
        &k,
        &Tensor::zeros(&ctx, &[2, 6, 513]),
        None,
        None,
    ));
    assert!(e.contains("dv = 513") && e.contains("512"), "{e}");
}

#[test]
fn kernel_run_op() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let (tq, tk, d) = (6, 7, 7);
    let (q, k, v) = (
        rand_vec(tq * d, 21),
        rand_vec(tk * d, 22),
        rand_vec(tk * d, 23),
    );
    let m = causal(7, f32::NEG_INFINITY)[..tq * tk].to_vec();
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    for (name, data, shape) in [
        ("q", &q, [tq, d]),
        ("k", &k, [tk, d]),
        ("v", &v, [tk, d]),
        ("mask", &m, [tq, tk]),
    ] {
        inputs
            .tensors
            .insert(name.into(), Tensor::from_slice(&ctx, data, &shape).unwrap());
    }
    let mut attrs = Attrs::default();
    attrs.set("scale", 0.25);
    let out = (find("attention").unwrap().run)(&inputs, &attrs).unwrap();
    let shapes = Shapes {
        bh: 1,
        tq,
        tk,
        d,
        dv: d,
    };
    let (want, want_lse) = reference::attention(&q, &k, &v, Some((&m, 1)), &shapes, 0.25);
    assert_eq!((out[0].0.as_str(), out[1].0.as_str()), ("y", "lse"));
    assert_close("y", &out[0].1.to_vec().unwrap(), &want, ATOL, RTOL);
    assert_close("lse", &out[1].1.to_vec().unwrap(), &want_lse, ATOL, RTOL);
}
