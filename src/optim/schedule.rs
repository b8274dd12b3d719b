//! Learning-rate schedules, evaluated on the host per step.

/// How the learning rate changes over the steps of a run.
#[derive(Clone, Debug, PartialEq)]
pub enum LrSchedule {
    /// The base rate at every step.
    Constant,
    /// Linear ramp from 0 to the base rate over `steps`, then constant.
    Warmup {
        /// Length of the ramp.
        steps: u64,
    },
    /// Multiply by `gamma` every `every` steps (PyTorch StepLR), after an
    /// optional linear warm-up.
    Step {
        /// Length of the warm-up ramp (0: none).
        warmup: u64,
        /// Steps between two decays.
        every: u64,
        /// Factor of each decay.
        gamma: f64,
    },
}

impl LrSchedule {
    /// Learning rate for the 1-based `step`.
    pub fn lr(&self, base: f64, step: u64) -> f64 {
        match *self {
            LrSchedule::Constant => base,
            LrSchedule::Warmup { steps } => base * warmup_factor(step, steps),
            LrSchedule::Step {
                warmup,
                every,
                gamma,
            } => {
                let decays = step.saturating_sub(1).checked_div(every).unwrap_or(0);
                base * warmup_factor(step, warmup) * gamma.powi(decays as i32)
            }
        }
    }
}

fn warmup_factor(step: u64, steps: u64) -> f64 {
    if steps == 0 || step >= steps {
        1.0
    } else {
        step as f64 / steps as f64
    }
}

#[cfg(test)]
mod tests {
    use super::LrSchedule;

    #[test]
    fn schedules() {
        assert_eq!(LrSchedule::Constant.lr(0.1, 7), 0.1);
        let w = LrSchedule::Warmup { steps: 4 };
        assert_eq!(w.lr(1.0, 1), 0.25);
        assert_eq!(w.lr(1.0, 4), 1.0);
        assert_eq!(w.lr(1.0, 100), 1.0);
        let s = LrSchedule::Step {
            warmup: 0,
            every: 10,
            gamma: 0.5,
        };
        assert_eq!(s.lr(1.0, 10), 1.0);
        assert_eq!(s.lr(1.0, 11), 0.5);
        assert_eq!(s.lr(1.0, 25), 0.25);
    }
}
