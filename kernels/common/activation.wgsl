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
