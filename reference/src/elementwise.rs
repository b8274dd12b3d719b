//! Elementwise ops on the CPU, in f64 internally so that the reference is more
//! accurate than the f32 kernels it checks.

/// Unary ops by name, with an optional scalar argument (see `apply_unary`).
pub fn unary(x: &[f32], op: &str, alpha: f32) -> Vec<f32> {
    x.iter()
        .map(|&v| apply_unary(op, v as f64, alpha as f64) as f32)
        .collect()
}

pub fn apply_unary(op: &str, x: f64, a: f64) -> f64 {
    match op {
        "neg" => -x,
        "exp" => x.exp(),
        "log" => x.ln(),
        "sqrt" => x.sqrt(),
        "rsqrt" => 1.0 / x.sqrt(),
        "abs" => x.abs(),
        "relu" => x.max(0.0),
        "sigmoid" => 1.0 / (1.0 + (-x).exp()),
        "tanh" => x.tanh(),
        "gelu" => {
            // 0.5 x (1 + tanh u) = x sigmoid(2u): the same value, without
            // 1 + tanh u rounding to 0 in f64 below x ~ -6.5.
            let u = (2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x.powi(3));
            x / (1.0 + (-2.0 * u).exp())
        }
        "gelu_erf" => x * normal_cdf(x),
        "silu" => x / (1.0 + (-x).exp()),
        "softplus" => {
            if x > 20.0 {
                x
            } else {
                x.exp().ln_1p()
            }
        }
        "square" => x * x,
        "recip" => 1.0 / x,
        "add_scalar" => x + a,
        "mul_scalar" => x * a,
        "pow_scalar" => x.powf(a),
        "clamp_min" => x.max(a),
        "clamp_max" => x.min(a),
        "gt" => {
            if x > a {
                1.0
            } else {
                0.0
            }
        }
        _ => panic!("reference: unknown unary op {op}"),
    }
}

pub fn apply_binary(op: &str, x: f64, y: f64) -> f64 {
    match op {
        "add" => x + y,
        "sub" => x - y,
        "mul" => x * y,
        "div" => x / y,
        "max" => x.max(y),
        "min" => x.min(y),
        "pow" => x.powf(y),
        "gt" => {
            if x > y {
                1.0
            } else {
                0.0
            }
        }
        _ => panic!("reference: unknown binary op {op}"),
    }
}

/// NumPy-style broadcast of two shapes; None when they are incompatible.
pub fn broadcast(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let rank = a.len().max(b.len());
    let pad = |s: &[usize]| -> Vec<usize> {
        let mut v = vec![1; rank - s.len()];
        v.extend_from_slice(s);
        v
    };
    let (a, b) = (pad(a), pad(b));
    a.iter()
        .zip(&b)
        .map(|(&x, &y)| {
            if x == y || y == 1 {
                Some(x)
            } else if x == 1 {
                Some(y)
            } else {
                None
            }
        })
        .collect()
}

/// Binary op with broadcasting: for each output multi-index, read each operand
/// at the same index clamped to 0 on its size-1 axes.
pub fn binary(
    a: &[f32],
    a_shape: &[usize],
    b: &[f32],
    b_shape: &[usize],
    op: &str,
) -> (Vec<f32>, Vec<usize>) {
    let out_shape = broadcast(a_shape, b_shape).expect("reference: shapes do not broadcast");
    let n: usize = out_shape.iter().product();
    let mut out = Vec::with_capacity(n);
    let mut index = vec![0usize; out_shape.len()];
    for _ in 0..n {
        let va = a[offset_of(&index, a_shape)] as f64;
        let vb = b[offset_of(&index, b_shape)] as f64;
        out.push(apply_binary(op, va, vb) as f32);
        increment(&mut index, &out_shape);
    }
    (out, out_shape)
}

/// Row-major offset in `shape` of the trailing-aligned multi-index `index`.
fn offset_of(index: &[usize], shape: &[usize]) -> usize {
    let skip = index.len() - shape.len();
    let mut off = 0;
    for (k, &size) in shape.iter().enumerate() {
        let i = if size == 1 { 0 } else { index[skip + k] };
        off = off * size + i;
    }
    off
}

fn increment(index: &mut [usize], shape: &[usize]) {
    for d in (0..shape.len()).rev() {
        index[d] += 1;
        if index[d] < shape[d] {
            return;
        }
        index[d] = 0;
    }
}

/// d/dx of the unary op at x (the derivative the backward kernel applies).
pub fn unary_derivative(op: &str, x: f64, a: f64) -> f64 {
    let s = 1.0 / (1.0 + (-x).exp());
    match op {
        "neg" => -1.0,
        "exp" => x.exp(),
        "log" => 1.0 / x,
        "sqrt" => 0.5 / x.sqrt(),
        "rsqrt" => -0.5 * x.powf(-1.5),
        "abs" => x.signum(),
        "relu" => (x > 0.0) as i32 as f64,
        "sigmoid" => s * (1.0 - s),
        "tanh" => 1.0 - x.tanh().powi(2),
        "gelu" => {
            // d/dx 0.5 x (1 + tanh u) = 0.5 (1 + t) + 0.5 x (1 - t^2) u', written
            // with 1 + t = 2 sig(2u) and 1 - t^2 = 4 sig(2u) sig(-2u) so that
            // neither term cancels when tanh u is near -1 (large negative x).
            let c = (2.0 / std::f64::consts::PI).sqrt();
            let u = c * (x + 0.044715 * x.powi(3));
            let du = c * (1.0 + 3.0 * 0.044715 * x * x);
            let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
            sig(2.0 * u) * (1.0 + 2.0 * x * sig(-2.0 * u) * du)
        }
        "gelu_erf" => {
            normal_cdf(x) + x * (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
        }
        "silu" => s * (1.0 + x * (1.0 - s)),
        "softplus" => {
            if x > 20.0 {
                1.0
            } else {
                s
            }
        }
        "square" => 2.0 * x,
        "recip" => -1.0 / (x * x),
        "add_scalar" => 1.0,
        "mul_scalar" => a,
        "pow_scalar" => a * x.powf(a - 1.0),
        "clamp_min" => (x >= a) as i32 as f64,
        "clamp_max" => (x <= a) as i32 as f64,
        "gt" => 0.0,
        _ => panic!("reference: unknown unary op {op}"),
    }
}

/// erf(z) in f64, for |z| < 3 from the series of positive terms
/// erf(z) = 2/sqrt(pi) exp(-z^2) sum_n 2^n z^(2n+1) / (1*3*...*(2n+1))
/// (no cancellation), beyond from `erfc`.
pub fn erf(z: f64) -> f64 {
    if z.abs() >= 3.0 {
        return z.signum() * (1.0 - erfc(z.abs()));
    }
    let (mut term, mut sum) = (z, z);
    let mut n = 0.0;
    while term.abs() > 1e-18 * sum.abs() {
        n += 1.0;
        term *= 2.0 * z * z / (2.0 * n + 1.0);
        sum += term;
    }
    2.0 / std::f64::consts::PI.sqrt() * (-z * z).exp() * sum
}

/// erfc(z) = 1 - erf(z) in f64. For z >= 3 from the continued fraction
/// erfc(z) = exp(-z^2)/sqrt(pi) / (z + (1/2)/(z + 1/(z + (3/2)/(z + ...))))
/// evaluated bottom-up from 200 levels (so the small tail is never 1 - erf);
/// below 3 as 1 - erf(z) (erfc(3) = 2.2e-5: at most ~5 digits of f64 lost).
pub fn erfc(z: f64) -> f64 {
    if z < 3.0 {
        return 1.0 - erf(z);
    }
    let mut f = z;
    for k in (1..=200).rev() {
        f = z + (k as f64 / 2.0) / f;
    }
    (-z * z).exp() / std::f64::consts::PI.sqrt() / f
}

/// The standard normal CDF Phi(x) = erfc(-x / sqrt 2) / 2.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Gradient of a unary op: gx = gy * f'(x).
pub fn unary_backward(x: &[f32], gy: &[f32], op: &str, alpha: f32) -> Vec<f32> {
    x.iter()
        .zip(gy)
        .map(|(&x, &g)| (g as f64 * unary_derivative(op, x as f64, alpha as f64)) as f32)
        .collect()
}

/// Sums `g` (of shape `g_shape`) over the axes along which `shape` was broadcast.
pub fn sum_to_shape(g: &[f32], g_shape: &[usize], shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let mut out = vec![0f64; n];
    let mut index = vec![0usize; g_shape.len()];
    for &v in g {
        out[offset_of(&index, shape)] += v as f64;
        increment(&mut index, g_shape);
    }
    out.into_iter().map(|v| v as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_add_by_hand() {
        let (out, shape) = binary(
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            &[2, 3],
            &[10.0, 20.0],
            &[2, 1],
            "add",
        );
        assert_eq!(shape, vec![2, 3]);
        assert_eq!(out, vec![11.0, 12.0, 13.0, 24.0, 25.0, 26.0]);
    }

    #[test]
    fn erf_against_tabulated_values() {
        // Abramowitz & Stegun table 7.1 / high-precision values.
        for (z, want) in [
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (-1.5, -0.966_105_146_475_310_7),
        ] {
            assert!((erf(z) - want).abs() < 1e-15, "erf({z}) = {}", erf(z));
        }
        for (z, want) in [
            (3.0, 2.209_049_699_858_544e-5),
            (5.0, 1.537_459_794_428_035e-12),
            (10.0, 2.088_487_583_762_545e-45),
        ] {
            assert!(
                ((erfc(z) - want) / want).abs() < 1e-13,
                "erfc({z}) = {:e}",
                erfc(z)
            );
        }
        // The two branches meet at 3.
        assert!((erfc(2.999_999_999) - erfc(3.0)).abs() < 1e-12);
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-16);
    }

    #[test]
    fn unary_by_hand() {
        assert_eq!(unary(&[-1.0, 2.0], "relu", 0.0), vec![0.0, 2.0]);
        assert!((unary(&[0.0], "sigmoid", 0.0)[0] - 0.5).abs() < 1e-7);
    }
}
