#![warn(missing_docs)]
//! The diffusion core, as MDM (Tevet et al., ICLR 2023) has it: the cosine
//! noise schedule of improved DDPM (Nichol & Dhariwal 2021) over 1000 steps,
//! a denoiser that predicts x0, a sinusoidal timestep embedding followed by
//! an MLP, classifier-free guidance by condition dropout, and ancestral DDPM
//! and DDIM sampling on the device with noise from the device RNG.
//!
//! A denoiser is anything that implements [`Denoiser`]: it maps (x_t, t,
//! condition or none) to the predicted x0 through the autograd, so the same
//! code trains it (on [`x0_loss`]) and samples from it ([`sample`]).
//! `docs/diffusion.md` gives the equations and the choices.

pub mod embedding;
pub mod guidance;
pub mod sampler;
pub mod schedule;
pub mod training;

pub use embedding::{sinusoidal_table, TimestepEmbedder};
pub use guidance::{drop_condition, keep_mask, CondDropout};
pub use sampler::{sample, Denoiser, Method, SamplerConfig};
pub use schedule::{NoiseSchedule, COSINE_S, MAX_BETA, STEPS};
pub use training::{draw_timesteps, noised, x0_loss, Noised};
