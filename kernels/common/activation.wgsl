// Activation functions shared by the elementwise ops and the fused matmul
// epilogues.

// tanh-approximated GELU; the tanh argument is clamped so it never overflows.
fn gelu_tanh(x: f32) -> f32 {
    let c = 0.7978845608028654; // sqrt(2/pi)
    let inner = clamp(c * (x + 0.044715 * x * x * x), -15.0, 15.0);
    return 0.5 * x * (1.0 + tanh(inner));
}

fn sigmoid(x: f32) -> f32 {
    // Two branches keep exp() from overflowing for large |x|.
    if x >= 0.0 {
        return 1.0 / (1.0 + exp(-x));
    }
    let e = exp(x);
    return e / (1.0 + e);
}

// d/dx gelu_tanh(x) = 0.5 (1 + t) + 0.5 x (1 - t^2) u' with t = tanh(u),
// u = c (x + 0.044715 x^3). Written with 1 + t = 2 sigmoid(2u) and
// 1 - t^2 = 4 sigmoid(2u) sigmoid(-2u), i.e. sigmoid(2u) (1 + 2 x sigmoid(-2u) u'),
// so nothing cancels when tanh(u) is near -1 (large negative x), where the
// tanh form loses every significant digit in f32. Beyond |x| = 20 the
// derivative is 0 or 1 to f32 precision; clamping keeps x^3 and u' finite.
fn gelu_tanh_grad(x: f32) -> f32 {
    let c = 0.7978845608028654; // sqrt(2/pi)
    let xc = clamp(x, -20.0, 20.0);
    let u2 = 2.0 * c * (xc + 0.044715 * xc * xc * xc);
    let du = c * (1.0 + 3.0 * 0.044715 * xc * xc);
    return sigmoid(u2) * (1.0 + 2.0 * xc * sigmoid(-u2) * du);
}

// The matmul epilogue's activation by code: 0 none, 1 relu, 2 gelu (tanh),
// 3 sigmoid, 4 tanh.
fn activate(x: f32, act: u32) -> f32 {
    switch act {
        case 1u: { return max(x, 0.0); }
        case 2u: { return gelu_tanh(x); }
        case 3u: { return sigmoid(x); }
        case 4u: { return tanh(clamp(x, -15.0, 15.0)); }
        default: { return x; }
    }
}
