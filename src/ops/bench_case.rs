//! The unit of benchmarking: one op (or a few) recorded into the encoder per
//! run. Every op family's `bench_cases` returns these; `latentact bench` and
//! the criterion benches time them (`bench::time_case`), and `bench`
//! re-exports the type.

use crate::runtime::Result;

/// One benchmark case: a name, the shape it runs at, and a closure that
/// records one run.
pub struct BenchCase {
    /// e.g. "matmul/subgroup": the op family and variant.
    pub name: String,
    /// The shape the case runs at (the operands' dimensions, family-specific).
    pub shape: Vec<usize>,
    /// Floating-point operations of one run, where the notion applies.
    pub flops: Option<f64>,
    /// Bytes one run reads and writes at the least (each operand once), for
    /// the GB/s of memory-bound ops; None where compute bounds the op.
    pub bytes: Option<f64>,
    /// Records one run into the encoder (the timer submits and waits after a batch).
    pub run: Box<dyn FnMut() -> Result<()>>,
}
