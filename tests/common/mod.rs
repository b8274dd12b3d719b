//! Shared helpers of the integration tests: the device context, seeded test
//! data, and the tolerance check |got - want| <= atol + rtol * |want|.
#![allow(dead_code)]

use std::sync::Arc;

use latentact::Context;

pub fn ctx() -> Arc<Context> {
    Context::shared().expect("a Vulkan adapter (install mesa-vulkan-drivers)")
}

/// Deterministic pseudo-random values in [-1, 1) (xorshift; independent of
/// the device RNG under test).
pub fn rand_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Asserts elementwise closeness, reporting the worst element.
#[track_caller]
pub fn assert_close(what: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: length {} vs reference {}",
        got.len(),
        want.len()
    );
    let mut worst: Option<(usize, f32)> = None;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let excess = (g - w).abs() - (atol + rtol * w.abs());
        let bad = !(excess <= 0.0 || g == w || (g.is_nan() && w.is_nan()));
        if bad && worst.is_none_or(|(_, e)| excess > e || excess.is_nan()) {
            worst = Some((i, excess));
        }
    }
    if let Some((i, _)) = worst {
        let count = got
            .iter()
            .zip(want)
            .filter(|(g, w)| {
                let within = matches!(
                    (*g - *w).abs().partial_cmp(&(atol + rtol * w.abs())),
                    Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
                );
                !within && *g != *w
            })
            .count();
        panic!(
            "{what}: {count}/{} elements out of tolerance (atol {atol}, rtol {rtol}); worst at {i}: got {} want {}",
            got.len(),
            got[i],
            want[i]
        );
    }
}
