//! Every matmul variant against the f64 reference: shapes that are not
//! multiples of any tile (the register tiles are 16 x 32, the shared-memory
//! tiles 64 x 64 x 16, vec4 packing pads to 4), every transpose combination,
//! batches with and without a shared weight, bias with each activation, and
//! the shape errors.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::matmul::{matmul, matmul_with, Activation, MatmulOpts, Variant};
use latentact::runtime::KernelVariant;
use latentact::{Context, Tensor};
use latentact_reference::matmul as reference;

/// Inputs are uniform in [-1, 1) and K <= 258, so sums stay below ~10 and the
/// f32 rounding error of a length-258 dot product stays well below 1e-4.
const ATOL: f32 = 1e-4;
const RTOL: f32 = 1e-4;

fn variants(ctx: &Context) -> Vec<Variant> {
    let all: Vec<Variant> = Variant::all()
        .iter()
        .copied()
        .filter(|v| v.is_supported(ctx))
        .collect();
    // Lavapipe (the CI adapter) has subgroups of 8: the subgroup kernel must
    // be tested there, not skipped.
    if ctx.has_subgroups() && ctx.info.subgroup_min_size >= 8 {
        assert!(all.contains(&Variant::RegisterSubgroup));
        assert!(all.contains(&Variant::Blocked));
    }
    all
}

/// Storage shape of an operand whose logical matrix is [rows, cols].
fn stored(batch: &[usize], rows: usize, cols: usize, transposed: bool) -> Vec<usize> {
    let mut s = batch.to_vec();
    if transposed {
        s.extend([cols, rows]);
    } else {
        s.extend([rows, cols]);
    }
    s
}

#[allow(clippy::too_many_arguments)]
fn check(
    variant: Variant,
    a_batch: &[usize],
    b_batch: &[usize],
    (m, n, k): (usize, usize, usize),
    trans_a: bool,
    trans_b: bool,
    with_bias: bool,
    activation: Activation,
) {
    let ctx = ctx();
    let a_shape = stored(a_batch, m, k, trans_a);
    let b_shape = stored(b_batch, k, n, trans_b);
    let seed = (m * 1000 + n * 10 + k) as u64;
    let av = rand_vec(a_shape.iter().product(), seed);
    let bv = rand_vec(b_shape.iter().product(), seed + 1);
    let biasv = rand_vec(n, seed + 2);
    let a = Tensor::from_slice(&ctx, &av, &a_shape).unwrap();
    let b = Tensor::from_slice(&ctx, &bv, &b_shape).unwrap();
    let bias = Tensor::from_slice(&ctx, &biasv, &[n]).unwrap();
    let opts = MatmulOpts {
        trans_a,
        trans_b,
        bias: with_bias.then_some(&bias),
        activation,
    };
    let what = format!(
        "{} a {a_shape:?} b {b_shape:?} trans ({trans_a}, {trans_b}) bias {with_bias} {}",
        variant.name(),
        activation.name()
    );
    let got = matmul_with(&a, &b, &opts, variant).unwrap_or_else(|e| panic!("{what}: {e}"));
    let (want, want_shape) = reference::matmul(
        &av,
        &a_shape,
        &bv,
        &b_shape,
        trans_a,
        trans_b,
        with_bias.then_some(&biasv[..]),
        activation.name(),
    );
    assert_eq!(got.shape(), &want_shape[..], "{what}: shape");
    assert_close(&what, &got.to_vec().unwrap(), &want, ATOL, RTOL);
}

const SHAPES: [(usize, usize, usize); 10] = [
    (1, 1, 1),
    (17, 33, 65),
    (130, 7, 258),
    (64, 64, 64),
    (3, 5, 7),
    // K a multiple of 4 with N not (and M a multiple of 4 with K not): the
    // 4 x 4 block packing of a transposed operand, with padded columns.
    (5, 12, 7),
    (8, 6, 30),
    // The same past the 16-row tile, where the blocked variant packs both
    // operands in 4 x 4 blocks: whole-vec4 packing of B = Wᵀ with N padded,
    // and the scalar packing when K is not a multiple of 4.
    (33, 10, 12),
    (40, 12, 9),
    // M % 4 == 0 over two tiles, the second partial: a transposed A packs
    // 4 lanes' blocks at a time.
    (36, 20, 44),
];

#[test]
fn every_variant_shape_and_transpose() {
    let ctx = ctx();
    for variant in variants(&ctx) {
        for &shape in &SHAPES {
            for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
                check(variant, &[], &[], shape, ta, tb, false, Activation::None);
            }
        }
    }
}

#[test]
fn batched_shared_weight_and_shared_left_operand() {
    let ctx = ctx();
    for variant in variants(&ctx) {
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            // Batch 3 of 3x5x7, both operands batched.
            check(
                variant,
                &[3],
                &[3],
                (3, 5, 7),
                ta,
                tb,
                false,
                Activation::None,
            );
            // Linear layer: [2, 3, M, K] x [K, N], the weight shared by all 6.
            check(
                variant,
                &[2, 3],
                &[],
                (17, 33, 18),
                ta,
                tb,
                true,
                Activation::None,
            );
            // Batch 2 of 8x12x6: K and M multiples of 4, N not.
            check(
                variant,
                &[2],
                &[2],
                (8, 12, 6),
                ta,
                tb,
                false,
                Activation::None,
            );
            // Rank-2 a against a batched b.
            check(
                variant,
                &[],
                &[4],
                (9, 6, 13),
                ta,
                tb,
                false,
                Activation::None,
            );
        }
    }
}

#[test]
fn bias_with_each_activation() {
    let ctx = ctx();
    for variant in variants(&ctx) {
        for activation in Activation::ALL {
            check(
                variant,
                &[],
                &[],
                (19, 37, 23),
                false,
                false,
                true,
                activation,
            );
        }
        // Epilogue without bias, and with transposed operands.
        check(
            variant,
            &[2],
            &[2],
            (5, 9, 4),
            true,
            true,
            true,
            Activation::Gelu,
        );
        check(
            variant,
            &[],
            &[],
            (33, 3, 8),
            false,
            false,
            false,
            Activation::Sigmoid,
        );
    }
}

/// The default variant on the adapter matches the explicitly chosen one.
#[test]
fn auto_variant_matches_reference() {
    let ctx = ctx();
    let auto = Variant::auto(&ctx);
    assert!(auto.is_supported(&ctx));
    check(
        auto,
        &[2],
        &[],
        (40, 70, 48),
        false,
        false,
        true,
        Activation::Relu,
    );
    let a = Tensor::from_slice(&ctx, &[1., 2., 3., 4.], &[2, 2]).unwrap();
    let b = Tensor::from_slice(&ctx, &[5., 6., 7., 8.], &[2, 2]).unwrap();
    let c = matmul(&a, &b, &MatmulOpts::default()).unwrap();
    assert_eq!(c.to_vec().unwrap(), vec![19., 22., 43., 50.]);
}

/// Pooled buffers are recycled without clearing: fill the pool with NaN
/// buffers first, so any padding or output element a kernel forgets to write
/// shows up as a NaN in the result.
#[test]
fn stale_pool_contents_do_not_leak() {
    let ctx = ctx();
    for len in [16usize, 64, 256, 1024, 4096, 16384] {
        let junk: Vec<Tensor> = (0..4)
            .map(|_| Tensor::from_slice(&ctx, &vec![f32::NAN; len], &[len]).unwrap())
            .collect();
        ctx.sync().unwrap();
        drop(junk);
    }
    for variant in variants(&ctx) {
        // K and N not multiples of 4: both operands get packed and padded.
        check(
            variant,
            &[],
            &[],
            (21, 30, 11),
            false,
            false,
            false,
            Activation::None,
        );
        check(
            variant,
            &[],
            &[],
            (6, 13, 10),
            true,
            true,
            true,
            Activation::Tanh,
        );
    }
}

/// K = 0 leaves act(bias); an empty M gives an empty result.
#[test]
fn degenerate_sizes() {
    let ctx = ctx();
    for variant in variants(&ctx) {
        let a = Tensor::zeros(&ctx, &[3, 0]);
        let b = Tensor::zeros(&ctx, &[0, 5]);
        let bias = Tensor::from_slice(&ctx, &[-1., 0., 1., 2., 3.], &[5]).unwrap();
        let opts = MatmulOpts {
            bias: Some(&bias),
            activation: Activation::Relu,
            ..Default::default()
        };
        let c = matmul_with(&a, &b, &opts, variant).unwrap();
        assert_eq!(c.shape(), &[3, 5]);
        assert_eq!(
            c.to_vec().unwrap(),
            [0., 0., 1., 2., 3.].repeat(3),
            "{}",
            variant.name()
        );
        let empty = Tensor::zeros(&ctx, &[0, 4]);
        let w = Tensor::zeros(&ctx, &[4, 6]);
        let c = matmul_with(&empty, &w, &MatmulOpts::default(), variant).unwrap();
        assert_eq!(c.shape(), &[0, 6]);
    }
}

#[test]
fn shape_errors_name_the_shapes() {
    let ctx = ctx();
    let a = Tensor::zeros(&ctx, &[4, 5]);
    let b = Tensor::zeros(&ctx, &[6, 7]);
    let err = matmul(&a, &b, &MatmulOpts::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("[4, 5]") && err.contains("[6, 7]") && err.contains("inner"),
        "{err}"
    );
    // With a read transposed, a [4, 5] gives K = 4 against b's 6.
    let err = matmul(
        &a,
        &b,
        &MatmulOpts {
            trans_a: true,
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("K = 4") && err.contains("K = 6"), "{err}");

    let a3 = Tensor::zeros(&ctx, &[2, 4, 5]);
    let b3 = Tensor::zeros(&ctx, &[3, 5, 7]);
    let err = matmul(&a3, &b3, &MatmulOpts::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("[2, 4, 5]") && err.contains("[3, 5, 7]") && err.contains("batch"),
        "{err}"
    );

    let w = Tensor::zeros(&ctx, &[5, 7]);
    let bias = Tensor::zeros(&ctx, &[6]);
    let err = matmul(
        &a,
        &w,
        &MatmulOpts {
            bias: Some(&bias),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("bias [6]") && err.contains("[7]"), "{err}");

    let v = Tensor::zeros(&ctx, &[5]);
    let err = matmul(&a, &v, &MatmulOpts::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("rank") && err.contains("[5]"), "{err}");

    let idx = Tensor::from_u32(&ctx, &[0; 35], &[5, 7]).unwrap();
    let err = matmul(&a, &idx, &MatmulOpts::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("U32"), "{err}");
}

/// Throughput of every variant at 256^3, 512^3 and 1024^3 (naive only up to
/// 512 on CPU adapters). Run with `cargo test --release --test matmul --
/// --ignored --nocapture`.
#[test]
#[ignore]
fn throughput_report() {
    let ctx = ctx();
    println!("adapter: {}", ctx.adapter_name());
    for variant in variants(&ctx) {
        for s in [256usize, 512, 1024] {
            let slow = matches!(variant, Variant::Naive | Variant::Tiled);
            if slow && s > 512 && ctx.kind == latentact::runtime::AdapterKind::Cpu {
                continue;
            }
            let data = rand_vec(s * s, s as u64);
            let a = Tensor::from_slice(&ctx, &data, &[s, s]).unwrap();
            let b = Tensor::from_slice(&ctx, &data, &[s, s]).unwrap();
            let mut case = latentact::bench::BenchCase {
                name: format!("matmul/{}", variant.name()),
                shape: vec![s, s, s],
                flops: Some(2.0 * (s * s * s) as f64),
                bytes: None,
                run: Box::new(move || {
                    matmul_with(&a, &b, &MatmulOpts::default(), variant).map(|_| ())
                }),
            };
            let r = latentact::bench::time_case(&ctx, &mut case, 2.0, "test").unwrap();
            println!(
                "{:<18} {s:>5}^3  {:>9.3} ms  {:>7.2} GFLOP/s",
                r.name,
                r.ms,
                r.gflops.unwrap()
            );
        }
    }
}

/// The `kernel run` entry: inputs by name, attributes parsed from strings.
#[test]
fn cli_op_parses_attributes() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let op = find("matmul").expect("matmul is registered");
    // a stored transposed: op(a) = [[1, 2]] ([1, 2]); b = [[1], [-3]].
    let mut tensors = std::collections::BTreeMap::new();
    tensors.insert(
        "a".to_string(),
        Tensor::from_slice(&ctx, &[1., 2.], &[2, 1]).unwrap(),
    );
    tensors.insert(
        "b".to_string(),
        Tensor::from_slice(&ctx, &[1., -3.], &[2, 1]).unwrap(),
    );
    tensors.insert(
        "bias".to_string(),
        Tensor::from_slice(&ctx, &[0.5], &[1]).unwrap(),
    );
    let inputs = Inputs {
        ctx: ctx.clone(),
        tensors,
    };
    for variant in ["auto", "naive", "tiled", "register", "subgroup", "blocked"] {
        let needs_subgroups = matches!(variant, "subgroup" | "blocked");
        if needs_subgroups && !Variant::RegisterSubgroup.is_supported(&ctx) {
            continue;
        }
        for (activation, want) in [("none", -4.5f32), ("relu", 0.0)] {
            let mut attrs = Attrs::default();
            attrs.set("trans_a", "true");
            attrs.set("activation", activation);
            attrs.set("variant", variant);
            let out = (op.run)(&inputs, &attrs).unwrap();
            assert_eq!(out[0].0, "y");
            assert_eq!(
                out[0].1.to_vec().unwrap(),
                vec![want],
                "{variant} {activation}"
            );
        }
    }
    let mut attrs = Attrs::default();
    attrs.set("activation", "swish");
    let err = (op.run)(&inputs, &attrs).unwrap_err().to_string();
    assert!(err.contains("swish"), "{err}");
    attrs.set("activation", "none");
    attrs.set("variant", "fast");
    let err = (op.run)(&inputs, &attrs).unwrap_err().to_string();
    assert!(err.contains("fast"), "{err}");
}

/// More than 65535 batches take several dispatches (the z limit).
#[test]
fn batches_beyond_one_dispatch() {
    let ctx = ctx();
    for variant in variants(&ctx) {
        let batches = 65_540;
        let av = rand_vec(batches * 3, 11);
        let bv = rand_vec(batches * 3 * 2, 12);
        let a = Tensor::from_slice(&ctx, &av, &[batches, 1, 3]).unwrap();
        let b = Tensor::from_slice(&ctx, &bv, &[batches, 3, 2]).unwrap();
        let got = matmul_with(&a, &b, &MatmulOpts::default(), variant)
            .unwrap()
            .to_vec()
            .unwrap();
        let (want, _) = reference::matmul(
            &av,
            &[batches, 1, 3],
            &bv,
            &[batches, 3, 2],
            false,
            false,
            None,
            "none",
        );
        assert_close(variant.name(), &got, &want, ATOL, RTOL);
    }
}

/// Large pre-activations saturate instead of overflowing into NaN.
#[test]
fn activations_saturate() {
    let ctx = ctx();
    let av: Vec<f32> = vec![1000.0, -1000.0, 90.0, -90.0, 0.5];
    let a = Tensor::from_slice(&ctx, &av, &[5, 1]).unwrap();
    let b = Tensor::from_slice(&ctx, &[1.0, 2.0], &[1, 2]).unwrap();
    for variant in variants(&ctx) {
        for activation in Activation::ALL {
            let opts = MatmulOpts {
                activation,
                ..Default::default()
            };
            let got = matmul_with(&a, &b, &opts, variant)
                .unwrap()
                .to_vec()
                .unwrap();
            let (want, _) = reference::matmul(
                &av,
                &[5, 1],
                &[1.0, 2.0],
                &[1, 2],
                false,
                false,
                None,
                activation.name(),
            );
            let what = format!("{} {}", variant.name(), activation.name());
            assert!(got.iter().all(|v| v.is_finite()), "{what}: {got:?}");
            assert_close(&what, &got, &want, ATOL, RTOL);
        }
    }
}
