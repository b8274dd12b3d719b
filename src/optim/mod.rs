#![warn(missing_docs)]
//! Optimisation: AdamW on the device, global gradient-norm clipping and
//! learning-rate schedules.

pub mod adamw;
pub mod schedule;

pub use adamw::{AdamW, AdamWConfig};
pub use schedule::LrSchedule;
