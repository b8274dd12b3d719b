//! Dropout with the device's counter-based RNG, and the RNG stream state that
//! training threads through every random op (and checkpoints).

use crate::autograd::{elementwise as ag, Var};
use crate::ops::elementwise::{self as ew, Unary};
use crate::ops::gumbel::uniform;
use crate::runtime::{shape_err, Result};

/// The counter-based RNG's state: everything needed to continue a stream
/// (checkpoints store it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RngState {
    /// The stream's seed.
    pub seed: u32,
    /// The counter of the next draw.
    pub offset: u64,
}

/// A stream of device random numbers: each draw of n values uses counters
/// offset..offset+n and advances the offset, so a run is reproducible from
/// (seed, offset) alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DeviceRng {
    /// The seed and the offset of the next draw (checkpoints store it).
    pub state: RngState,
}

impl DeviceRng {
    /// A stream at offset 0.
    pub fn new(seed: u32) -> DeviceRng {
        DeviceRng {
            state: RngState { seed, offset: 0 },
        }
    }

    /// (seed, counter offset) for the next `n` values. The kernels count in
    /// u32, so the high half of the 64-bit offset is folded into the seed.
    pub fn take(&mut self, n: usize) -> (u32, u32) {
        let off = self.state.offset;
        self.state.offset += n as u64;
        let seed = self.state.seed ^ ((off >> 32) as u32).wrapping_mul(0x9E37_79B9);
        (seed, off as u32)
    }
}

/// Whether layers run in training mode, and the RNG they draw from.
#[derive(Clone, Debug)]
pub struct Mode {
    /// Training (dropout on, codes sampled) or evaluation.
    pub train: bool,
    /// The device random stream training draws from.
    pub rng: DeviceRng,
}

impl Mode {
    /// Training mode with a fresh stream of `seed`.
    pub fn train(seed: u32) -> Mode {
        Mode {
            train: true,
            rng: DeviceRng::new(seed),
        }
    }
    /// Evaluation mode (draws nothing).
    pub fn eval() -> Mode {
        Mode {
            train: false,
            rng: DeviceRng::new(0),
        }
    }
}

/// Zeroes each element with probability p and scales the rest by 1/(1-p)
/// (PyTorch's inverted dropout); the identity outside training or at p = 0.
pub fn dropout(x: &Var, p: f32, mode: &mut Mode) -> Result<Var> {
    if !(0.0..1.0).contains(&p) {
        return Err(shape_err("dropout", format!("p = {p} must be in [0, 1)")));
    }
    if !mode.train || p == 0.0 {
        return Ok(x.clone());
    }
    let n = x.value.numel();
    let (seed, offset) = mode.rng.take(n);
    let u = uniform(x.value.ctx(), n, seed, offset)?.reshape(x.shape())?;
    let keep = ew::unary(
        &ew::unary(&u, Unary::GreaterThan(p))?,
        Unary::MulScalar(1.0 / (1.0 - p)),
    )?;
    ag::mul(x, &x.tape().constant(keep))
}
