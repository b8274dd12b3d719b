#![warn(missing_docs)]
//! Neural-network layers with PyTorch semantics and parameter names.

pub mod init;
pub mod params;

pub use init::HostRng;
pub use params::{Bound, ParamStore};
pub mod linear;

pub use conv::{Conv3d, MaxPool3d};
pub use linear::{LayerNorm, Linear, Mlp};
pub mod attention;

pub use attention::MultiheadAttention;
pub mod dropout;
pub mod transformer;

pub use dropout::{DeviceRng, Mode, RngState};
pub use transformer::{FfnActivation, TransformerDecoderLayer, TransformerEncoderLayer};
pub mod conv;
