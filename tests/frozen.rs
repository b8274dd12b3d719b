//! `Context::with_frozen`: inside the scope, a matmul operand packed from a
//! frozen weight, and a slice of one, are made once and reused, with the same
//! bits as outside; writing a frozen tensor fails; the scope ends cleanly.

mod common;

use common::{ctx, rand_vec};
use latentact::ops::matmul::{matmul, MatmulOpts};
use latentact::ops::shape::slice;
use latentact::Tensor;

fn bits(t: &Tensor) -> Vec<u32> {
    t.to_vec().unwrap().iter().map(|v| v.to_bits()).collect()
}

/// x [5, 29] @ wᵀ with w [3 * 37, 29]: K = 29 is no multiple of 4, so w is
/// packed on every call; each third of w (a slice, as attention takes its q,
/// k and v weights) is packed too.
#[test]
fn frozen_weights_are_packed_once_with_the_same_results() {
    let ctx = ctx();
    let x = Tensor::from_slice(&ctx, &rand_vec(5 * 29, 1), &[5, 29]).unwrap();
    let w = Tensor::from_slice(&ctx, &rand_vec(111 * 29, 2), &[111, 29]).unwrap();
    let opts = MatmulOpts {
        trans_b: true,
        ..Default::default()
    };
    let product = |w: &Tensor| matmul(&x, w, &opts).unwrap();
    let thirds = |w: &Tensor| -> Vec<Tensor> {
        (0..3)
            .map(|i| product(&slice(w, 0, 37 * i, 37 * (i + 1)).unwrap()))
            .collect()
    };
    let want_full = bits(&product(&w));
    let want_thirds: Vec<Vec<u32>> = thirds(&w).iter().map(bits).collect();

    let (hits, got) = ctx.with_frozen([&w], || {
        let first = (bits(&product(&w)), thirds(&w));
        let after_first = ctx.frozen_hits();
        let second = (bits(&product(&w)), thirds(&w));
        (ctx.frozen_hits() - after_first, [first, second])
    });
    // The second round reuses the whole pack, 3 slices and their 3 packs.
    assert_eq!(hits, 7);
    for (full, parts) in got {
        assert_eq!(full, want_full);
        let parts: Vec<Vec<u32>> = parts.iter().map(bits).collect();
        assert_eq!(parts, want_thirds);
    }
    assert_eq!(ctx.frozen_hits(), 0, "the scope must end with its call");
}

#[test]
fn tensors_not_frozen_are_not_cached() {
    let ctx = ctx();
    let x = Tensor::from_slice(&ctx, &rand_vec(4 * 9, 3), &[4, 9]).unwrap();
    let w = Tensor::from_slice(&ctx, &rand_vec(6 * 9, 4), &[6, 9]).unwrap();
    let frozen = Tensor::from_slice(&ctx, &rand_vec(6, 5), &[6]).unwrap();
    let opts = MatmulOpts {
        trans_b: true,
        ..Default::default()
    };
    let hits = ctx.with_frozen([&frozen], || {
        matmul(&x, &w, &opts).unwrap();
        matmul(&x, &w, &opts).unwrap();
        slice(&w, 0, 1, 3).unwrap();
        slice(&w, 0, 1, 3).unwrap();
        ctx.frozen_hits()
    });
    assert_eq!(hits, 0);
}

#[test]
fn a_frozen_tensor_cannot_be_written_until_the_scope_ends() {
    let ctx = ctx();
    let w = Tensor::from_slice(&ctx, &[1.0, 2.0, 3.0], &[3]).unwrap();
    let err = ctx
        .with_frozen([&w], || w.write(&[4.0, 5.0, 6.0]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("frozen") && err.contains("[3]"), "{err}");
    // A nested scope runs in the outer one: still frozen.
    let nested = ctx.with_frozen([&w], || ctx.with_frozen([], || w.write(&[0.0; 3])));
    assert!(nested.is_err());
    w.write(&[4.0, 5.0, 6.0]).unwrap();
    assert_eq!(w.to_vec().unwrap(), vec![4.0, 5.0, 6.0]);
}
