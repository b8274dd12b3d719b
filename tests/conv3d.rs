//! conv3d against the seven-loop reference: batch 1 and 2, the model's
//! channel pairs plus odd ones, volumes not multiple of the 4-wide x block,
//! kernel sizes 1, 2, 3 and mixed, padding 0..2, bias and fused ReLU.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::conv3d::{conv3d, conv3d_with, Conv3dVariant};
use latentact::runtime::KernelVariant;
use latentact::Tensor;
use latentact_reference::conv3d as reference;

/// f32 accumulation over at most 16 * 27 products of values in [-1, 1].
const ATOL: f32 = 5e-5;
const RTOL: f32 = 1e-5;

struct Case {
    x: [usize; 5],
    w: [usize; 5],
    padding: usize,
    bias: bool,
    relu: bool,
}

fn check(case: &Case, seed: u64) {
    let ctx = ctx();
    let x = rand_vec(case.x.iter().product(), seed);
    let w = rand_vec(case.w.iter().product(), seed + 1);
    let b = rand_vec(case.w[0], seed + 2);
    let tx = Tensor::from_slice(&ctx, &x, &case.x).unwrap();
    let tw = Tensor::from_slice(&ctx, &w, &case.w).unwrap();
    let tb = Tensor::from_slice(&ctx, &b, &[case.w[0]]).unwrap();
    let y = conv3d(&tx, &tw, case.bias.then_some(&tb), case.padding, case.relu).unwrap();
    let (want, shape) = reference::conv3d(
        &x,
        case.x,
        &w,
        case.w,
        case.bias.then_some(&b[..]),
        case.padding,
        case.relu,
    );
    let what = format!(
        "conv3d x {:?} w {:?} pad {} bias {} relu {}",
        case.x, case.w, case.padding, case.bias, case.relu
    );
    assert_eq!(y.shape(), &shape[..], "{what}");
    assert_close(&what, &y.to_vec().unwrap(), &want, ATOL, RTOL);
}

#[test]
fn model_channel_pairs_kernel3_pad1() {
    let cases = [
        (1, 1, 4, [16, 16, 16]),
        (2, 3, 4, [5, 6, 7]),
        (2, 4, 8, [8, 8, 8]),
        (1, 8, 8, [4, 4, 4]),
        (2, 8, 16, [2, 2, 2]),
        (2, 16, 16, [1, 1, 1]),
    ];
    for (k, &(n, cin, cout, [d, h, w])) in cases.iter().enumerate() {
        check(
            &Case {
                x: [n, cin, d, h, w],
                w: [cout, cin, 3, 3, 3],
                padding: 1,
                bias: true,
                relu: true,
            },
            10 + k as u64,
        );
    }
}

#[test]
fn odd_channels_and_awkward_volumes() {
    let cases = [
        ([1, 3, 5, 6, 7], [5, 3, 3, 3, 3], 1),
        ([2, 1, 7, 5, 6], [1, 1, 3, 3, 3], 1),
        ([1, 2, 3, 3, 3], [7, 2, 3, 3, 3], 0),
        ([2, 5, 1, 3, 9], [3, 5, 3, 3, 3], 1),
        ([1, 1, 1, 1, 1], [1, 1, 3, 3, 3], 1),
        ([1, 2, 3, 4, 5], [6, 2, 3, 3, 3], 2),
    ];
    for (k, &(x, w, padding)) in cases.iter().enumerate() {
        for (bias, relu) in [(false, false), (true, false), (false, true)] {
            check(
                &Case {
                    x,
                    w,
                    padding,
                    bias,
                    relu,
                },
                100 + k as u64,
            );
        }
    }
}

#[test]
fn kernel_sizes_one_two_and_mixed() {
    let cases = [
        ([2, 3, 5, 6, 7], [5, 3, 1, 1, 1], 0),
        ([1, 4, 5, 6, 7], [8, 4, 1, 1, 1], 1),
        ([2, 2, 5, 6, 7], [3, 2, 2, 2, 2], 0),
        ([1, 3, 4, 5, 6], [4, 3, 2, 2, 2], 1),
        ([1, 2, 5, 6, 7], [3, 2, 3, 2, 1], 1),
        ([1, 1, 6, 6, 9], [2, 1, 1, 3, 5], 2),
        ([1, 2, 4, 4, 4], [2, 2, 4, 4, 4], 0),
    ];
    for (k, &(x, w, padding)) in cases.iter().enumerate() {
        check(
            &Case {
                x,
                w,
                padding,
                bias: true,
                relu: false,
            },
            200 + k as u64,
        );
    }
}

#[test]
fn bad_shapes_are_clear_errors() {
    let ctx = ctx();
    let x = Tensor::zeros(&ctx, &[1, 2, 4, 4, 4]);
    let w_bad_cin = Tensor::zeros(&ctx, &[4, 3, 3, 3, 3]);
    let err = conv3d(&x, &w_bad_cin, None, 1, false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("[1, 2, 4, 4, 4]")
            && err.contains("[4, 3, 3, 3, 3]")
            && err.contains("channels"),
        "{err}"
    );

    let w_big = Tensor::zeros(&ctx, &[4, 2, 7, 3, 3]);
    let err = conv3d(&x, &w_big, None, 1, false).unwrap_err().to_string();
    assert!(
        err.contains("kernel size 7") && err.contains("[4, 2, 7, 3, 3]"),
        "{err}"
    );

    let w = Tensor::zeros(&ctx, &[4, 2, 3, 3, 3]);
    let bias = Tensor::zeros(&ctx, &[3]);
    let err = conv3d(&x, &w, Some(&bias), 1, false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("bias [3]") && err.contains("[4]"), "{err}");

    let x4 = Tensor::zeros(&ctx, &[2, 4, 4, 4]);
    let err = conv3d(&x4, &w, None, 1, false).unwrap_err().to_string();
    assert!(
        err.contains("[2, 4, 4, 4]") && err.contains("[N, Cin, D, H, W]"),
        "{err}"
    );
}

#[test]
fn aligned_and_general_variants_agree_with_reference() {
    // Widths multiple of 4 take the aligned (or, for one input channel on
    // CPU adapters, the column) variant by default; force each that applies.
    let ctx = ctx();
    let cases = [
        ([2, 1, 4, 5, 8], [4, 1, 3, 3, 3], 1),
        ([1, 3, 3, 2, 12], [5, 3, 3, 3, 5], 2),
        ([1, 2, 3, 3, 8], [3, 2, 1, 1, 1], 0),
        ([1, 2, 2, 3, 8], [2, 2, 2, 2, 5], 2),
        ([1, 1, 2, 2, 4], [1, 1, 1, 1, 9], 4),
        // One input channel, 3x3x3 (the column variant), batch 1-3.
        ([3, 1, 16, 16, 16], [4, 1, 3, 3, 3], 1),
        ([2, 1, 5, 7, 8], [5, 1, 3, 3, 3], 1),
        ([1, 1, 3, 2, 4], [3, 1, 3, 3, 3], 1),
        ([1, 1, 6, 5, 8], [8, 1, 3, 3, 3], 2),
        ([2, 1, 5, 6, 10], [4, 1, 3, 3, 3], 3),
        ([3, 4, 8, 8, 8], [8, 4, 3, 3, 3], 1),
        // Odd numbers of 4-channel blocks: the aligned kernel takes two
        // blocks per invocation, the last one alone.
        ([2, 2, 4, 4, 8], [9, 2, 3, 3, 3], 1),
        ([1, 3, 4, 3, 4], [12, 3, 3, 3, 3], 1),
    ];
    for (k, &(xs, ws, padding)) in cases.iter().enumerate() {
        let x = rand_vec(xs.iter().product(), 300 + k as u64);
        let w = rand_vec(ws.iter().product(), 400 + k as u64);
        let b = rand_vec(ws[0], 500 + k as u64);
        let (want, shape) = reference::conv3d(&x, xs, &w, ws, Some(&b), padding, true);
        let tx = Tensor::from_slice(&ctx, &x, &xs).unwrap();
        let tw = Tensor::from_slice(&ctx, &w, &ws).unwrap();
        let tb = Tensor::from_slice(&ctx, &b, &[ws[0]]).unwrap();
        let ow = shape[4];
        for &variant in Conv3dVariant::all() {
            if !variant.supports(&xs, &ws, ow) {
                continue;
            }
            let y = conv3d_with(&tx, &tw, Some(&tb), padding, true, Some(variant)).unwrap();
            assert_eq!(y.shape(), &shape[..]);
            let what = format!("conv3d {variant:?} x {xs:?} w {ws:?} pad {padding}");
            assert_close(&what, &y.to_vec().unwrap(), &want, ATOL, RTOL);
            // Without bias and ReLU: negative outputs pass through.
            let y = conv3d_with(&tx, &tw, None, padding, false, Some(variant)).unwrap();
            let (want_plain, _) = reference::conv3d(&x, xs, &w, ws, None, padding, false);
            let what = format!("conv3d {variant:?} x {xs:?} w {ws:?} pad {padding} plain");
            assert_close(&what, &y.to_vec().unwrap(), &want_plain, ATOL, RTOL);
        }
    }
    // The aligned variant refuses widths it cannot handle.
    let x = Tensor::zeros(&ctx, &[1, 1, 4, 4, 6]);
    let w = Tensor::zeros(&ctx, &[1, 1, 3, 3, 3]);
    let err = conv3d_with(&x, &w, None, 1, false, Some(Conv3dVariant::Aligned))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("Aligned") && err.contains("[1, 1, 4, 4, 6]"),
        "{err}"
    );
}

#[test]
fn cli_op_runs_with_named_inputs_and_attrs() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let x = rand_vec(2 * 3 * 5 * 6 * 7, 900);
    let w = rand_vec(4 * 3 * 27, 901);
    let b = rand_vec(4, 902);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert(
        "x".into(),
        Tensor::from_slice(&ctx, &x, &[2, 3, 5, 6, 7]).unwrap(),
    );
    inputs.tensors.insert(
        "weight".into(),
        Tensor::from_slice(&ctx, &w, &[4, 3, 3, 3, 3]).unwrap(),
    );
    inputs
        .tensors
        .insert("bias".into(), Tensor::from_slice(&ctx, &b, &[4]).unwrap());
    let mut attrs = Attrs::default();
    attrs.set("padding", 1);
    attrs.set("relu", true);
    let out = (find("conv3d").unwrap().run)(&inputs, &attrs).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].0, "y");
    let (want, _) = reference::conv3d(&x, [2, 3, 5, 6, 7], &w, [4, 3, 3, 3, 3], Some(&b), 1, true);
    assert_close("cli conv3d", &out[0].1.to_vec().unwrap(), &want, ATOL, RTOL);
    // Without bias and attributes: padding 0, no ReLU.
    inputs.tensors.remove("bias");
    let out = (find("conv3d").unwrap().run)(&inputs, &Attrs::default()).unwrap();
    let (want, shape) = reference::conv3d(&x, [2, 3, 5, 6, 7], &w, [4, 3, 3, 3, 3], None, 0, false);
    assert_eq!(out[0].1.shape(), &shape[..]);
    assert_close(
        "cli conv3d plain",
        &out[0].1.to_vec().unwrap(),
        &want,
        ATOL,
        RTOL,
    );
}

/// PyTorch's Conv3d stride against the reference at awkward shapes: odd
/// sizes, stride 2 and 3 (and mixed per axis), padding 0..2, sizes where the
/// last window does not reach the end (PyTorch rounds the output down), with
/// and without bias and ReLU. The stride-1 case goes through the same entry
/// point as a check that the wrappers agree.
#[test]
fn strided_matches_reference_at_awkward_shapes() {
    use latentact::ops::conv3d::{conv3d_strided, conv3d_strided_with};
    let ctx = ctx();
    // (x, w, padding, stride)
    let cases: [StridedCase; 8] = [
        ([1, 1, 7, 7, 7], [2, 1, 3, 3, 3], 1, [2, 2, 2]),
        ([2, 3, 5, 6, 7], [5, 3, 3, 3, 3], 0, [2, 2, 2]),
        ([1, 2, 9, 8, 11], [3, 2, 3, 2, 3], 2, [3, 3, 3]),
        ([1, 2, 5, 7, 9], [4, 2, 2, 3, 3], 1, [1, 2, 3]),
        ([2, 1, 4, 5, 6], [1, 1, 1, 1, 1], 0, [3, 2, 2]),
        ([1, 4, 6, 6, 6], [6, 4, 3, 3, 3], 1, [2, 1, 2]),
        ([1, 1, 3, 3, 3], [2, 1, 3, 3, 3], 0, [2, 2, 2]),
        ([1, 2, 8, 8, 8], [3, 2, 3, 3, 3], 1, [1, 1, 1]),
    ];
    for (k, &(xs, ws, padding, stride)) in cases.iter().enumerate() {
        let x = rand_vec(xs.iter().product(), 1300 + k as u64);
        let w = rand_vec(ws.iter().product(), 1400 + k as u64);
        let b = rand_vec(ws[0], 1500 + k as u64);
        let tx = Tensor::from_slice(&ctx, &x, &xs).unwrap();
        let tw = Tensor::from_slice(&ctx, &w, &ws).unwrap();
        let tb = Tensor::from_slice(&ctx, &b, &[ws[0]]).unwrap();
        for (bias, relu) in [(true, true), (false, false)] {
            let (want, shape) = reference::conv3d_strided(
                &x,
                xs,
                &w,
                ws,
                bias.then_some(&b[..]),
                padding,
                stride,
                relu,
            );
            let y = conv3d_strided(&tx, &tw, bias.then_some(&tb), padding, stride, relu).unwrap();
            assert_eq!(y.shape(), &shape[..], "x {xs:?} w {ws:?} stride {stride:?}");
            let what =
                format!("conv3d x {xs:?} w {ws:?} pad {padding} stride {stride:?} bias {bias}");
            assert_close(&what, &y.to_vec().unwrap(), &want, ATOL, RTOL);
        }
    }
    // Output sizes are PyTorch's floor((in + 2p - k) / s) + 1.
    let x = Tensor::zeros(&ctx, &[1, 1, 8, 9, 10]);
    let w = Tensor::zeros(&ctx, &[1, 1, 3, 3, 3]);
    let y = conv3d_strided(&x, &w, None, 1, [2, 3, 4], false).unwrap();
    assert_eq!(y.shape(), &[1, 1, 4, 3, 3]);
    // The fast variants are stride-1 only, and stride 0 is an error.
    let err = conv3d_strided_with(
        &x,
        &w,
        None,
        1,
        [2, 2, 2],
        false,
        Some(Conv3dVariant::Aligned),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("Aligned") && err.contains("stride 1"), "{err}");
    let err = conv3d_strided(&x, &w, None, 1, [1, 0, 1], false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("stride") && err.contains("[1, 0, 1]"), "{err}");
}

/// (x shape, weight shape, padding, stride).
type StridedCase = ([usize; 5], [usize; 5], usize, [usize; 3]);
