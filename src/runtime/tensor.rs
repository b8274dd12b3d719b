//! Device tensors: a pooled storage buffer, a shape and an element type.
//! Contiguous row-major always; `reshape` is a view sharing the buffer, while
//! transpose/permute/slice are explicit copies (ops in `crate::ops::shape`).

use std::fmt;
use std::sync::Arc;

use super::context::Context;
use super::error::{shape_err, Error, Result};

/// Element type on the device. Floats are f32; indices, labels and argmin
/// results are u32. (f16/bf16 exist only at the I/O edge, through `half`.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// 32-bit unsigned integer.
    U32,
}

/// A tensor's buffer: a pooled one goes back to the pool when the last
/// tensor using it drops; a host's (`Tensor::from_buffer`) is only dropped.
pub struct DeviceBuffer {
    ctx: Arc<Context>,
    buffer: Option<wgpu::Buffer>,
    pooled: bool,
}

impl DeviceBuffer {
    /// The wgpu buffer.
    pub fn raw(&self) -> &wgpu::Buffer {
        self.buffer.as_ref().expect("buffer present until drop")
    }
}

impl Drop for DeviceBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            self.ctx.release(b, self.pooled);
        }
    }
}

/// A device array: a shape, a dtype and a shared buffer (clones share it; views may share it too).
#[derive(Clone)]
pub struct Tensor {
    buf: Arc<DeviceBuffer>,
    shape: Vec<usize>,
    dtype: DType,
}

impl fmt::Debug for Tensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Tensor({:?}, {:?})", self.dtype, self.shape)
    }
}

/// The element count of `shape`.
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

impl Tensor {
    /// Uninitialised tensor (for op outputs that every element is written to).
    pub fn empty(ctx: &Arc<Context>, shape: &[usize], dtype: DType) -> Tensor {
        let bytes = (numel(shape) * 4) as u64;
        let buffer = ctx.pool.take(&ctx.device, bytes);
        Tensor {
            buf: Arc::new(DeviceBuffer {
                ctx: ctx.clone(),
                buffer: Some(buffer),
                pooled: true,
            }),
            shape: shape.to_vec(),
            dtype,
        }
    }

    /// Wraps a host's buffer as a tensor, without a copy. The buffer needs
    /// `STORAGE` usage (every kernel binds it as a storage buffer), plus
    /// `COPY_SRC` for readback and `deep_clone`, and `COPY_DST` for `write`
    /// and `zero_`. It must hold at least `numel · 4` bytes rounded up to a
    /// multiple of 16 (vec4 kernels read whole vec4s); bytes past the
    /// tensor's are left alone. The tensor never returns the buffer to the
    /// pool. Work the host recorded into the buffer must be submitted before
    /// our ops are, or recorded in the same encoder (`Context::record_into`).
    pub fn from_buffer(
        ctx: &Arc<Context>,
        buffer: wgpu::Buffer,
        shape: &[usize],
        dtype: DType,
    ) -> Result<Tensor> {
        let op = "Tensor::from_buffer";
        if !buffer.usage().contains(wgpu::BufferUsages::STORAGE) {
            return Err(Error::Buffer {
                op: op.into(),
                msg: format!(
                    "the buffer's usage {} lacks STORAGE, which every kernel binds",
                    usage_names(buffer.usage())
                ),
            });
        }
        let need = ((numel(shape) * 4) as u64).div_ceil(16).max(1) * 16;
        if buffer.size() < need {
            return Err(Error::Buffer {
                op: op.into(),
                msg: format!(
                    "a {shape:?} tensor needs a buffer of at least {need} bytes \
                     (4 per element, rounded up to 16); this one has {}",
                    buffer.size()
                ),
            });
        }
        Ok(Tensor {
            buf: Arc::new(DeviceBuffer {
                ctx: ctx.clone(),
                buffer: Some(buffer),
                pooled: false,
            }),
            shape: shape.to_vec(),
            dtype,
        })
    }

    /// Hands the tensor's buffer to the host, without a copy: it leaves the
    /// pool for good. A pooled buffer has `STORAGE | COPY_SRC | COPY_DST`
    /// usage and its size class as size (at least `numel · 4` bytes; the
    /// tensor's values come first, the rest is undefined). Recorded work is
    /// submitted first (unless it records into a host's encoder, which keeps
    /// its order), so host work submitted afterwards sees the values. Fails,
    /// handing the tensor back, while a view or clone shares the buffer.
    pub fn into_buffer(self) -> std::result::Result<wgpu::Buffer, (Tensor, Error)> {
        if let Err(e) = self.ctx().flush_unless_recording() {
            return Err((self, e));
        }
        match Arc::try_unwrap(self.buf) {
            Ok(mut device_buffer) => {
                let buffer = device_buffer
                    .buffer
                    .take()
                    .expect("buffer present until drop");
                // Leaves the context's bookkeeping (the host owns it now).
                device_buffer.ctx.release_tracking(&buffer);
                Ok(buffer)
            }
            Err(buf) => {
                let t = Tensor {
                    buf,
                    shape: self.shape,
                    dtype: self.dtype,
                };
                let e = Error::Buffer {
                    op: "Tensor::into_buffer".into(),
                    msg: format!(
                        "tensor {:?}: other tensors (views or clones) share its buffer",
                        t.shape
                    ),
                };
                Err((t, e))
            }
        }
    }

    /// An f32 tensor of zeros.
    pub fn zeros(ctx: &Arc<Context>, shape: &[usize]) -> Tensor {
        let t = Tensor::empty(ctx, shape, DType::F32);
        t.zero_();
        t
    }

    /// An f32 tensor with host data (`data.len()` must equal the shape's element count).
    pub fn from_slice(ctx: &Arc<Context>, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        check_len("Tensor::from_slice", data.len(), shape)?;
        let t = Tensor::empty(ctx, shape, DType::F32);
        ctx.upload(t.buffer(), 0, bytemuck::cast_slice(data));
        Ok(t)
    }

    /// A u32 tensor with host data (`data.len()` must equal the shape's element count).
    pub fn from_u32(ctx: &Arc<Context>, data: &[u32], shape: &[usize]) -> Result<Tensor> {
        check_len("Tensor::from_u32", data.len(), shape)?;
        let t = Tensor::empty(ctx, shape, DType::U32);
        ctx.upload(t.buffer(), 0, bytemuck::cast_slice(data));
        Ok(t)
    }

    /// An f32 tensor with every element `value`.
    pub fn full(ctx: &Arc<Context>, value: f32, shape: &[usize]) -> Tensor {
        let data = vec![value; numel(shape)];
        Tensor::from_slice(ctx, &data, shape).expect("length matches by construction")
    }

    /// Overwrites the tensor with zeros (recorded, not immediate).
    pub fn zero_(&self) {
        let bytes = (self.numel() * 4) as u64;
        if bytes > 0 {
            self.ctx().clear(self.buffer(), 0, bytes.div_ceil(4) * 4);
        }
    }

    /// Overwrites the tensor with host data of the same length.
    pub fn write(&self, data: &[f32]) -> Result<()> {
        check_len("Tensor::write", data.len(), &self.shape)?;
        if self.ctx().is_frozen(self) {
            return Err(shape_err(
                "Tensor::write",
                format!(
                    "the tensor {:?} is frozen by Context::with_frozen",
                    self.shape
                ),
            ));
        }
        self.expect_usage("Tensor::write", wgpu::BufferUsages::COPY_DST)?;
        self.ctx()
            .upload(self.buffer(), 0, bytemuck::cast_slice(data));
        Ok(())
    }

    /// The address of its buffer: the same for every view of one tensor
    /// (`Context::with_frozen` knows tensors by it).
    pub(crate) fn buffer_address(&self) -> usize {
        Arc::as_ptr(&self.buf) as usize
    }

    /// The context the tensor lives on.
    pub fn ctx(&self) -> &Arc<Context> {
        &self.buf.ctx
    }
    /// Its wgpu buffer (which may be larger than the tensor).
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buf.raw()
    }
    /// Its shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    /// Its element type.
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    /// Its element count.
    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }
    /// Its number of axes.
    pub fn rank(&self) -> usize {
        self.shape.len()
    }
    /// Size of axis `i`; negative counts from the end.
    pub fn dim(&self, i: isize) -> usize {
        let r = self.shape.len() as isize;
        self.shape[(if i < 0 { r + i } else { i }) as usize]
    }
    /// True when both tensors share one device buffer (views).
    pub fn same_buffer(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.buf, &other.buf)
    }

    /// A view with another shape of the same element count.
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        if numel(shape) != self.numel() {
            return Err(shape_err(
                "reshape",
                format!(
                    "cannot view {:?} ({} elements) as {:?} ({} elements)",
                    self.shape,
                    self.numel(),
                    shape,
                    numel(shape)
                ),
            ));
        }
        Ok(Tensor {
            buf: self.buf.clone(),
            shape: shape.to_vec(),
            dtype: self.dtype,
        })
    }

    /// A new tensor with a copy of this one's data.
    pub fn deep_clone(&self) -> Tensor {
        let t = Tensor::empty(self.ctx(), &self.shape, self.dtype);
        let bytes = (self.numel() * 4) as u64;
        if bytes > 0 {
            self.ctx().copy(self.buffer(), 0, t.buffer(), 0, bytes);
        }
        t
    }

    /// Reads an f32 tensor back to the host (submits pending work and waits).
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        self.expect_readable("Tensor::to_vec", DType::F32)?;
        let bytes = self
            .ctx()
            .read_bytes(self.buffer(), 0, (self.numel() * 4) as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Reads a u32 tensor back to the host (submits pending work and waits).
    pub fn to_vec_u32(&self) -> Result<Vec<u32>> {
        self.expect_readable("Tensor::to_vec_u32", DType::U32)?;
        let bytes = self
            .ctx()
            .read_bytes(self.buffer(), 0, (self.numel() * 4) as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// [`Tensor::to_vec`] as a future: the readback that works on the web too.
    pub async fn to_vec_async(&self) -> Result<Vec<f32>> {
        self.expect_readable("Tensor::to_vec_async", DType::F32)?;
        let bytes = self
            .ctx()
            .read_bytes_async(self.buffer(), 0, (self.numel() * 4) as u64)
            .await?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// [`Tensor::to_vec_u32`] as a future.
    pub async fn to_vec_u32_async(&self) -> Result<Vec<u32>> {
        self.expect_readable("Tensor::to_vec_u32_async", DType::U32)?;
        let bytes = self
            .ctx()
            .read_bytes_async(self.buffer(), 0, (self.numel() * 4) as u64)
            .await?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    fn expect_readable(&self, op: &str, dtype: DType) -> Result<()> {
        self.expect_usage(op, wgpu::BufferUsages::COPY_SRC)?;
        if self.dtype != dtype {
            return Err(shape_err(
                op,
                format!(
                    "tensor {:?} is {:?}, not {}",
                    self.shape,
                    self.dtype,
                    format!("{dtype:?}").to_lowercase()
                ),
            ));
        }
        Ok(())
    }

    /// Single value of a one-element tensor.
    pub fn item(&self) -> Result<f32> {
        if self.numel() != 1 {
            return Err(shape_err(
                "Tensor::item",
                format!(
                    "tensor {:?} has {} elements, not 1",
                    self.shape,
                    self.numel()
                ),
            ));
        }
        Ok(self.to_vec()?[0])
    }

    /// Host buffers (`from_buffer`) may lack the copy usages.
    fn expect_usage(&self, op: &str, usage: wgpu::BufferUsages) -> Result<()> {
        let has = self.buffer().usage();
        if !has.contains(usage) {
            return Err(Error::Buffer {
                op: op.into(),
                msg: format!(
                    "tensor {:?}: its buffer's usage {} lacks {}",
                    self.shape,
                    usage_names(has),
                    usage_names(usage)
                ),
            });
        }
        Ok(())
    }

    /// Checks the element type, naming the op and the argument.
    pub fn expect_dtype(&self, op: &str, arg: &str, dtype: DType) -> Result<()> {
        if self.dtype != dtype {
            return Err(shape_err(
                op,
                format!(
                    "{arg} {:?} must be {:?}, got {:?}",
                    self.shape, dtype, self.dtype
                ),
            ));
        }
        Ok(())
    }
}

/// "STORAGE | COPY_DST" rather than "BufferUsages(STORAGE | COPY_DST)".
fn usage_names(usage: wgpu::BufferUsages) -> String {
    let names: Vec<&str> = usage.iter_names().map(|(name, _)| name).collect();
    if names.is_empty() {
        "(none)".into()
    } else {
        names.join(" | ")
    }
}

fn check_len(op: &str, len: usize, shape: &[usize]) -> Result<()> {
    if len != numel(shape) {
        return Err(shape_err(
            op,
            format!(
                "{} values given for shape {:?} ({} elements)",
                len,
                shape,
                numel(shape)
            ),
        ));
    }
    Ok(())
}
