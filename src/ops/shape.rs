//! (to be written: see issue 2)

use crate::runtime::Result;

pub fn cli_ops() -> Vec<crate::ops::registry::KernelOp> {
    Vec::new()
}

pub fn bench_cases(
    _ctx: &std::sync::Arc<crate::runtime::Context>,
) -> Result<Vec<crate::bench::BenchCase>> {
    Ok(Vec::new())
}
