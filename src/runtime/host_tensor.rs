//! A tensor on the host: what safetensors files hold (`tensor_io` reads and
//! writes them) and what the kernel-run registry feeds the ops.

use std::sync::Arc;

use super::{Context, DType, Result, Tensor};

/// A tensor on the host, as read from or written to a file.
#[derive(Clone, Debug, PartialEq)]
pub enum HostTensor {
    /// 32-bit floats.
    F32 {
        /// The dimensions, outermost first.
        shape: Vec<usize>,
        /// The values, row-major.
        data: Vec<f32>,
    },
    /// 32-bit unsigned integers.
    U32 {
        /// The dimensions, outermost first.
        shape: Vec<usize>,
        /// The values, row-major.
        data: Vec<u32>,
    },
}

impl HostTensor {
    /// The dimensions, outermost first.
    pub fn shape(&self) -> &[usize] {
        match self {
            HostTensor::F32 { shape, .. } | HostTensor::U32 { shape, .. } => shape,
        }
    }

    /// A device copy.
    pub fn to_device(&self, ctx: &Arc<Context>) -> Result<Tensor> {
        match self {
            HostTensor::F32 { shape, data } => Tensor::from_slice(ctx, data, shape),
            HostTensor::U32 { shape, data } => Tensor::from_u32(ctx, data, shape),
        }
    }

    /// Reads `t` back from the device.
    pub fn from_device(t: &Tensor) -> Result<HostTensor> {
        Ok(match t.dtype() {
            DType::F32 => HostTensor::F32 {
                shape: t.shape().to_vec(),
                data: t.to_vec()?,
            },
            DType::U32 => HostTensor::U32 {
                shape: t.shape().to_vec(),
                data: t.to_vec_u32()?,
            },
        })
    }
}
