//! Buffer pool: storage buffers are recycled by size class so that a training
//! step does not allocate hundreds of fresh buffers. Sizes are rounded up to a
//! power of two below 1 MiB and to a multiple of 1 MiB above, which bounds the
//! waste at 2x for small buffers and a few percent for large ones.

use std::collections::HashMap;
use std::sync::Mutex;

/// The usages of every pooled buffer: storage, copy source and copy destination.
pub const BUFFER_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

const MIB: u64 = 1 << 20;

/// The size a request of `bytes` is rounded up to (at least 16).
pub fn size_class(bytes: u64) -> u64 {
    let bytes = bytes.max(16);
    if bytes <= MIB {
        bytes.next_power_of_two()
    } else {
        bytes.div_ceil(MIB) * MIB
    }
}

/// Idle storage buffers by size class, and counts of allocations and reuses.
#[derive(Default)]
pub struct BufferPool {
    free: Mutex<HashMap<u64, Vec<wgpu::Buffer>>>,
    stats: Mutex<PoolStats>,
}

/// Counts of the pool's work.
#[derive(Default, Clone, Copy, Debug)]
pub struct PoolStats {
    /// Buffers created.
    pub allocated: u64,
    /// Requests served by an idle buffer.
    pub reused: u64,
    /// Bytes of all buffers created.
    pub bytes_allocated: u64,
}

impl BufferPool {
    /// A buffer of at least `bytes` bytes (contents undefined).
    pub fn take(&self, device: &wgpu::Device, bytes: u64) -> wgpu::Buffer {
        let class = size_class(bytes);
        if let Some(buf) = self
            .free
            .lock()
            .unwrap()
            .get_mut(&class)
            .and_then(|v| v.pop())
        {
            self.stats.lock().unwrap().reused += 1;
            return buf;
        }
        let mut stats = self.stats.lock().unwrap();
        stats.allocated += 1;
        stats.bytes_allocated += class;
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("latentact.tensor"),
            size: class,
            usage: BUFFER_USAGE,
            mapped_at_creation: false,
        })
    }

    /// Returns a buffer to the idle list of its size class.
    pub fn give_back(&self, buf: wgpu::Buffer) {
        self.free
            .lock()
            .unwrap()
            .entry(buf.size())
            .or_default()
            .push(buf);
    }

    /// The counts so far.
    pub fn stats(&self) -> PoolStats {
        *self.stats.lock().unwrap()
    }

    /// Frees every idle buffer (e.g. after a large one-off computation).
    pub fn trim(&self) {
        self.free.lock().unwrap().clear();
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;

    #[test]
    fn size_classes() {
        assert_eq!(size_class(0), 16);
        assert_eq!(size_class(17), 32);
        assert_eq!(size_class(1 << 20), 1 << 20);
        assert_eq!(size_class((1 << 20) + 1), 2 << 20);
        assert_eq!(size_class((5 << 20) - 3), 5 << 20);
    }
}
