//! softmax / log_softmax against the reference: row lengths around and off
//! the workgroup sizes, every kernel variant, huge and -inf logits, and the
//! error cases.

mod common;

use common::{assert_close, ctx, rand_vec};
use latentact::ops::reduce::RowVariant;
use latentact::ops::softmax::{log_softmax, softmax, softmax_with};
use latentact::Tensor;
use latentact_reference::softmax as reference;

const ATOL: f32 = 1e-5;
const RTOL: f32 = 1e-4;

fn check(data: &[f32], shape: &[usize], variant: Option<RowVariant>) {
    let ctx = ctx();
    let n = *shape.last().unwrap();
    let x = Tensor::from_slice(&ctx, data, shape).unwrap();
    for log in [false, true] {
        let what = format!("log={log} {shape:?} {variant:?}");
        let y = softmax_with(&x, log, variant).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(y.shape(), shape);
        let want = if log {
            reference::log_softmax(data, n)
        } else {
            reference::softmax(data, n)
        };
        assert_close(&what, &y.to_vec().unwrap(), &want, ATOL, RTOL);
    }
}

#[test]
fn row_lengths_and_variants() {
    for (rows, n) in [
        (3, 1),
        (5, 7),
        (4, 33),
        (2, 64),
        (3, 257),
        (2, 1000),
        (2, 4099),
        (130, 30),
    ] {
        // Logits spread over [-8, 8) so the exps span several decades.
        let data: Vec<f32> = rand_vec(rows * n, n as u64)
            .iter()
            .map(|v| v * 8.0)
            .collect();
        check(&data, &[rows, n], None);
        for v in RowVariant::available(&ctx()) {
            check(&data, &[rows, n], Some(v));
        }
    }
}

#[test]
fn higher_rank_is_over_the_last_axis() {
    let data = rand_vec(2 * 3 * 17, 5);
    check(&data, &[2, 3, 17], None);
    check(&data, &[2, 3, 1, 17], None);
}

#[test]
fn huge_and_minus_infinite_logits() {
    // Offsets of +-1000 overflow exp without the max shift; -inf entries
    // get probability 0 (log-prob -inf) while the rest of the row is normal.
    let mut data: Vec<f32> = rand_vec(4 * 40, 9).iter().map(|v| v * 4.0).collect();
    for v in &mut data[..40] {
        *v += 1000.0;
    }
    for v in &mut data[40..80] {
        *v -= 1000.0;
    }
    for i in [80, 85, 119, 120, 159] {
        data[i] = f32::NEG_INFINITY;
    }
    for v in RowVariant::available(&ctx()) {
        check(&data, &[4, 40], Some(v));
    }
}

#[test]
fn fully_minus_infinite_row_is_nan_like_pytorch() {
    let ctx = ctx();
    let mut data = vec![f32::NEG_INFINITY; 2 * 5];
    data[5..].copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0]);
    let x = Tensor::from_slice(&ctx, &data, &[2, 5]).unwrap();
    for v in RowVariant::available(&ctx) {
        let y = softmax_with(&x, false, Some(v)).unwrap().to_vec().unwrap();
        assert!(y[..5].iter().all(|v| v.is_nan()), "{v:?}: {y:?}");
        let want = reference::softmax(&data[5..], 5);
        assert_close(&format!("{v:?} finite row"), &y[5..], &want, ATOL, RTOL);
    }
}

#[test]
fn rows_sum_to_one_and_many_rows_use_the_2d_grid() {
    let ctx = ctx();
    let (rows, n) = (70000, 3);
    let data = rand_vec(rows * n, 2);
    let x = Tensor::from_slice(&ctx, &data, &[rows, n]).unwrap();
    for v in RowVariant::available(&ctx) {
        let y = softmax_with(&x, false, Some(v)).unwrap().to_vec().unwrap();
        let sums: Vec<f32> = y.chunks(n).map(|r| r.iter().sum()).collect();
        assert_close(
            &format!("{v:?} row sums"),
            &sums,
            &vec![1.0; rows],
            1e-6,
            0.0,
        );
        assert_close(
            &format!("{v:?}"),
            &y,
            &reference::softmax(&data, n),
            ATOL,
            RTOL,
        );
    }
}

#[test]
fn errors_name_the_shapes() {
    let ctx = ctx();
    let u = Tensor::from_u32(&ctx, &[1, 2, 3], &[3]).unwrap();
    let err = softmax(&u).unwrap_err().to_string();
    assert!(err.contains("softmax") && err.contains("[3]"), "{err}");
    let empty = Tensor::zeros(&ctx, &[0, 4]);
    assert_eq!(log_softmax(&empty).unwrap().shape(), &[0, 4]);
}

#[test]
fn kernel_run_ops() {
    use latentact::op_table::find_forward as find;
    use latentact::ops::registry::{Attrs, Inputs};
    let ctx = ctx();
    let data = rand_vec(2 * 9, 12);
    let mut inputs = Inputs {
        ctx: ctx.clone(),
        tensors: Default::default(),
    };
    inputs.tensors.insert(
        "x".into(),
        Tensor::from_slice(&ctx, &data, &[2, 9]).unwrap(),
    );
    for (name, want) in [
        ("softmax", reference::softmax(&data, 9)),
        ("log_softmax", reference::log_softmax(&data, 9)),
    ] {
        let out = (find(name).unwrap().run)(&inputs, &Attrs::default()).unwrap();
        assert_eq!(out[0].0, "y");
        assert_close(name, &out[0].1.to_vec().unwrap(), &want, ATOL, RTOL);
    }
}
