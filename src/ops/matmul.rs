//! Batched matmul with optional transposes and a fused bias/activation
//! epilogue: `out = act(op(a) @ op(b) + bias)`.
//!
//! Four kernels (`kernels/matmul_{naive,tiled,register,subgroup}.wgsl`), the
//! [`MATMUL`] family, chosen per adapter by [`Variant::auto`] unless the
//! context forces one:
//! - [`Variant::Naive`]: one output per invocation, the baseline.
//! - [`Variant::Tiled`]: shared-memory tiles with barriers, the GPU default.
//! - [`Variant::Blocked`]: barrier-free register tiles sharing A with
//!   `subgroupBroadcast`, both operands packed in 4 x 4 blocks, the CPU
//!   (lavapipe) default.
//! - [`Variant::RegisterSubgroup`]: the same tiles over row-major operands.
//! - [`Variant::Register`]: the same tiles without subgroups, for CPU adapters
//!   that lack them.
//!
//! The two register variants read both operands as row-major vec4 rows with a
//! zero-padded inner dimension; operands that are transposed or not aligned to
//! 4 are first copied into that layout by `kernels/matmul_pack.wgsl`.

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{
    grid_1d, shape_err, AdapterKind, Context, DType, Family, KernelVariant, Params, Result, Tensor,
};

const NAIVE_SOURCE: Source = crate::kernel_source!("matmul_naive.wgsl");
const TILED_SOURCE: Source = crate::kernel_source!("matmul_tiled.wgsl");
const REGISTER_SOURCE: Source = crate::kernel_source!("matmul_register.wgsl");
const SUBGROUP_SOURCE: Source = crate::kernel_source!("matmul_subgroup.wgsl");
const PACK_SOURCE: Source = crate::kernel_source!("matmul_pack.wgsl");

crate::params! {
    /// Parameters of the naive and tiled kernels (`kernels/common/matmul_strided.wgsl`).
    pub(crate) struct StridedParams = Params {
        m: u32,
        n: u32,
        k: u32,
        // bit 0: A stored as [K, M]; bit 1: B stored as [N, K]; bit 2: add
        // bias; bits 8..11: activation.
        flags: u32,
        // Batch strides in floats (0 for a broadcast operand).
        a_batch: u32,
        b_batch: u32,
        c_batch: u32,
        // First batch of this dispatch (batches beyond 65535 take several).
        batch_base: u32,
    }
}

crate::params! {
    /// Parameters of the register kernels (`kernels/common/matmul_packed.wgsl`).
    pub(crate) struct PackedParams = Params {
        m: u32,
        n: u32,
        // Padded inner dimension (multiple of 4).
        kp: u32,
        // bit 2: add bias; bits 8..11: activation.
        flags: u32,
        // Batch strides: A and B in vec4 units, C in floats.
        a_batch: u32,
        b_batch: u32,
        c_batch: u32,
        // First batch of this dispatch.
        batch_base: u32,
        // Row strides of A and B in vec4 units.
        lda4: u32,
        ldb4: u32,
        _pad0: u32,
        _pad1: u32,
    }
}

crate::params! {
    /// Parameters of `kernels/matmul_pack.wgsl`.
    pub(crate) struct PackParams = Params {
        rows: u32,
        cols: u32,
        rows_p: u32,
        cols4: u32,
        // bit 0: the source is stored transposed, as [cols, rows].
        flags: u32,
        // Source batch stride in floats, destination batch stride in vec4s.
        src_batch: u32,
        dst_batch: u32,
        batch_base: u32,
    }
}

/// Parameters with a first-batch field, for dispatches split along z.
trait BatchBase: Params {
    fn set_batch_base(&mut self, base: u32);
}

macro_rules! batch_base {
    ($($t:ty),*) => {$(
        impl BatchBase for $t {
            fn set_batch_base(&mut self, base: u32) {
                self.batch_base = base;
            }
        }
    )*};
}
batch_base!(StridedParams, PackedParams, PackParams);

const NAIVE: Kernel<StridedParams> = Kernel::new(NAIVE_SOURCE, "matmul_naive");
const TILED: Kernel<StridedParams> = Kernel::new(TILED_SOURCE, "matmul_tiled");
const SUBGROUP_32: Kernel<PackedParams> = Kernel::new(SUBGROUP_SOURCE, "matmul_subgroup_32");
const SUBGROUP_16: Kernel<PackedParams> = Kernel::new(SUBGROUP_SOURCE, "matmul_subgroup_16");
const BLOCKED_32: Kernel<PackedParams> = Kernel::new(SUBGROUP_SOURCE, "matmul_blocked_32");
const REGISTER: Kernel<PackedParams> = Kernel::new(REGISTER_SOURCE, "matmul_register");
const PACK: Kernel<PackParams> = Kernel::new(PACK_SOURCE, "pack");
const PACK_T4: Kernel<PackParams> = Kernel::new(PACK_SOURCE, "pack_t4");
const PACK_BLOCKS: Kernel<PackParams> = Kernel::new(PACK_SOURCE, "pack_blocks");
const PACK_BLOCKS_SCALAR: Kernel<PackParams> = Kernel::new(PACK_SOURCE, "pack_blocks_scalar");
const PACK_BLOCKS_A_T4: Kernel<PackParams> = Kernel::new(PACK_SOURCE, "pack_blocks_a_t4");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    NAIVE.info(),
    TILED.info(),
    SUBGROUP_32.info(),
    SUBGROUP_16.info(),
    BLOCKED_32.info(),
    REGISTER.info(),
    PACK.info(),
    PACK_T4.info(),
    PACK_BLOCKS.info(),
    PACK_BLOCKS_SCALAR.info(),
    PACK_BLOCKS_A_T4.info(),
];

/// Most workgroups a dispatch may have along one axis (WebGPU's limit).
const MAX_GROUPS: usize = 65535;
/// Output tile width of the register variants in vec4 columns (one per lane).
const REG_TILE_N4: usize = 8;

/// Elementwise function applied to every output after the bias.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Activation {
    /// No activation.
    #[default]
    None,
    /// max(z, 0).
    Relu,
    /// tanh approximation, as PyTorch's `gelu(approximate="tanh")`.
    Gelu,
    /// 1 / (1 + e^−z).
    Sigmoid,
    /// tanh z.
    Tanh,
}

impl Activation {
    /// Every activation, for tests and benchmarks.
    pub const ALL: [Activation; 5] = [
        Activation::None,
        Activation::Relu,
        Activation::Gelu,
        Activation::Sigmoid,
        Activation::Tanh,
    ];

    /// The code the kernels switch on (bits 8..11 of their `flags`).
    fn code(self) -> u32 {
        match self {
            Activation::None => 0,
            Activation::Relu => 1,
            Activation::Gelu => 2,
            Activation::Sigmoid => 3,
            Activation::Tanh => 4,
        }
    }

    /// The name `kernel run` and the benchmarks use.
    pub fn name(self) -> &'static str {
        match self {
            Activation::None => "none",
            Activation::Relu => "relu",
            Activation::Gelu => "gelu",
            Activation::Sigmoid => "sigmoid",
            Activation::Tanh => "tanh",
        }
    }

    /// The activation of a name (`none`, `relu`, ...).
    pub fn parse(s: &str) -> Option<Activation> {
        Activation::ALL.into_iter().find(|a| a.name() == s)
    }
}

/// Options of [`matmul`]. `bias` has shape `[N]` and is added to every row.
#[derive(Clone, Copy, Debug, Default)]
pub struct MatmulOpts<'a> {
    /// a is stored as [..batch, K, M].
    pub trans_a: bool,
    /// b is stored as [..batch, N, K].
    pub trans_b: bool,
    /// A bias `[N]` added to every row of the product.
    pub bias: Option<&'a Tensor>,
    /// Applied after the bias.
    pub activation: Activation,
}

/// Which kernel computes the product. All give the same results (up to
/// floating-point summation order); they differ in speed per adapter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// One invocation per output element.
    Naive,
    /// Shared-memory tiles (GPUs).
    Tiled,
    /// Barrier-free register tiles (CPU adapters).
    Register,
    /// Register tiles with operands shared by `subgroupBroadcast`.
    RegisterSubgroup,
    /// The subgroup tiles over operands packed in 4 x 4 blocks (lavapipe).
    Blocked,
}

/// The matmul family (`LATENTACT_VARIANT=matmul=tiled`).
pub const MATMUL: Family<Variant> = Family::new("matmul");

impl KernelVariant for Variant {
    fn all() -> &'static [Variant] {
        &[
            Variant::Naive,
            Variant::Tiled,
            Variant::Register,
            Variant::RegisterSubgroup,
            Variant::Blocked,
        ]
    }

    fn name(self) -> &'static str {
        match self {
            Variant::Naive => "naive",
            Variant::Tiled => "tiled",
            Variant::Register => "register",
            Variant::RegisterSubgroup => "subgroup",
            Variant::Blocked => "blocked",
        }
    }

    /// The subgroup ones need a fitting subgroup size.
    fn is_supported(self, ctx: &Context) -> bool {
        !matches!(self, Variant::RegisterSubgroup | Variant::Blocked) || subgroup_tiles_fit(ctx)
    }
}

impl Variant {
    /// The fastest variant on this adapter: shared-memory tiles on GPUs,
    /// barrier-free register tiles on CPU implementations, where barriers are
    /// coroutine switches and shared memory is no faster than global memory.
    pub fn auto(ctx: &Context) -> Variant {
        match ctx.kind {
            AdapterKind::Gpu => Variant::Tiled,
            AdapterKind::Cpu if subgroup_tiles_fit(ctx) => Variant::Blocked,
            AdapterKind::Cpu => Variant::Register,
        }
    }
}

/// The subgroup kernel's 8-invocation workgroup must be a single subgroup.
fn subgroup_tiles_fit(ctx: &Context) -> bool {
    ctx.has_subgroups() && ctx.info.subgroup_min_size >= 8
}

/// `act(op(a) @ op(b) + bias)` with the variant the context forces, else the
/// one chosen for the adapter.
pub fn matmul(a: &Tensor, b: &Tensor, opts: &MatmulOpts) -> Result<Tensor> {
    let ctx = a.ctx();
    let plan = plan(a, b, opts)?;
    let auto = || match Variant::auto(ctx) {
        Variant::Blocked if !blocks_pay(&plan) => Variant::RegisterSubgroup,
        v => v,
    };
    let variant = MATMUL.pick(ctx, "matmul", None, |_| true, auto)?;
    run_planned(plan, a, b, opts, variant)
}

/// Plain `a @ b`.
pub fn mm(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    matmul(a, b, &MatmulOpts::default())
}

/// The problem after shape checks: `batches` products of [m, k] x [k, n].
struct Plan {
    label: String,
    m: usize,
    n: usize,
    k: usize,
    batches: usize,
    /// Whether each operand has one matrix per batch (else one shared matrix).
    a_batched: bool,
    b_batched: bool,
    out_shape: Vec<usize>,
}

fn plan(a: &Tensor, b: &Tensor, opts: &MatmulOpts) -> Result<Plan> {
    let label = format!(
        "matmul a {:?}{} x b {:?}{}",
        a.shape(),
        if opts.trans_a { " (trans_a)" } else { "" },
        b.shape(),
        if opts.trans_b { " (trans_b)" } else { "" },
    );
    a.expect_dtype(&label, "a", DType::F32)?;
    b.expect_dtype(&label, "b", DType::F32)?;
    for (name, t) in [("a", a), ("b", b)] {
        if t.rank() < 2 {
            return Err(shape_err(
                &label,
                format!("{name} {:?} must have rank >= 2", t.shape()),
            ));
        }
    }
    let (a_batch, a_mat) = a.shape().split_at(a.rank() - 2);
    let (b_batch, b_mat) = b.shape().split_at(b.rank() - 2);
    let (m, k) = if opts.trans_a {
        (a_mat[1], a_mat[0])
    } else {
        (a_mat[0], a_mat[1])
    };
    let (kb, n) = if opts.trans_b {
        (b_mat[1], b_mat[0])
    } else {
        (b_mat[0], b_mat[1])
    };
    if k != kb {
        return Err(shape_err(
            &label,
            format!(
                "inner dimensions differ: a {:?} gives K = {k}, b {:?} gives K = {kb}",
                a.shape(),
                b.shape()
            ),
        ));
    }
    if !a_batch.is_empty() && !b_batch.is_empty() && a_batch != b_batch {
        return Err(shape_err(
            &label,
            format!(
                "batch dimensions differ: a {:?} has {a_batch:?}, b {:?} has {b_batch:?} \
                 (they must be equal, or one operand must have none)",
                a.shape(),
                b.shape()
            ),
        ));
    }
    if let Some(bias) = opts.bias {
        bias.expect_dtype(&label, "bias", DType::F32)?;
        if bias.shape() != [n] {
            return Err(shape_err(
                &label,
                format!("bias {:?} must have shape [{n}] (N)", bias.shape()),
            ));
        }
    }
    let batch_shape = if a_batch.is_empty() { b_batch } else { a_batch };
    let mut out_shape = batch_shape.to_vec();
    out_shape.extend([m, n]);
    let batches: usize = batch_shape.iter().product();
    let mut plan = Plan {
        label,
        m,
        n,
        k,
        batches,
        a_batched: !a_batch.is_empty(),
        b_batched: !b_batch.is_empty(),
        out_shape,
    };
    // A batch of row-major A against one shared B is one tall product
    // (the linear-layer case): fewer, fuller tiles. Not past the row count
    // the smallest (8-row) tiles can cover in one dispatch.
    if plan.a_batched && !plan.b_batched && !opts.trans_a && batches * m <= MAX_GROUPS * 8 {
        plan.m *= batches;
        plan.batches = 1;
        plan.a_batched = false;
    }
    // Offsets in the kernels are u32.
    let kp = k.next_multiple_of(4);
    let biggest = [
        a.numel(),
        b.numel(),
        batches * m * n,
        batches * m * kp,
        batches * kp * n.next_multiple_of(4),
    ];
    if biggest.iter().any(|&e| e > u32::MAX as usize) {
        return Err(shape_err(
            &plan.label,
            "more than 2^32 elements in one operand".to_string(),
        ));
    }
    Ok(plan)
}

/// `act(op(a) @ op(b) + bias)` computed by `variant`.
pub fn matmul_with(a: &Tensor, b: &Tensor, opts: &MatmulOpts, variant: Variant) -> Result<Tensor> {
    run_planned(plan(a, b, opts)?, a, b, opts, variant)
}

/// `matmul_with` for a product already planned (checked) from a, b and opts.
fn run_planned(
    plan: Plan,
    a: &Tensor,
    b: &Tensor,
    opts: &MatmulOpts,
    variant: Variant,
) -> Result<Tensor> {
    let ctx = a.ctx();
    if !variant.is_supported(ctx) {
        return Err(shape_err(
            &plan.label,
            format!(
                "variant {} needs subgroup operations with subgroups of at least 8 \
                 invocations; adapter {} has {}",
                variant.name(),
                ctx.adapter_name(),
                if ctx.has_subgroups() {
                    format!(
                        "subgroup sizes {}..{}",
                        ctx.info.subgroup_min_size, ctx.info.subgroup_max_size
                    )
                } else {
                    "none".to_string()
                }
            ),
        ));
    }
    MATMUL.ran(ctx, variant);
    let out = Tensor::empty(ctx, &plan.out_shape, DType::F32);
    if out.numel() == 0 {
        return Ok(out);
    }
    let mut flags = opts.activation.code() << 8;
    if opts.bias.is_some() {
        flags |= 4;
    }
    match variant {
        Variant::Naive | Variant::Tiled => launch_strided(&plan, a, b, opts, flags, variant, &out)?,
        // The blocked tile is 32 rows: a shorter product takes the 16-row one.
        Variant::Blocked if plan.m > 16 => launch_blocked(&plan, a, b, opts, flags, &out)?,
        Variant::Register | Variant::RegisterSubgroup | Variant::Blocked => {
            launch_register(&plan, a, b, opts, flags, variant, &out)?
        }
    }
    Ok(out)
}

/// Dispatches `batches` batches in chunks of at most 65535 along z;
/// `batch_base` is the first batch of each chunk.
fn dispatch_batches<P: BatchBase>(
    ctx: &Context,
    label: &str,
    kernel: &Kernel<P>,
    params: &mut P,
    buffers: &[&wgpu::Buffer],
    groups_xy: [u32; 2],
    batches: usize,
) -> Result<()> {
    for base in (0..batches).step_by(MAX_GROUPS) {
        params.set_batch_base(base as u32);
        let z = (batches - base).min(MAX_GROUPS) as u32;
        ctx.launch(kernel)
            .label(label)
            .params(params)
            .bind(buffers)
            .grid([groups_xy[0], groups_xy[1], z])?;
    }
    Ok(())
}

/// Naive and tiled kernels: both read the operands in place through their
/// strides, transposed or not.
fn launch_strided(
    plan: &Plan,
    a: &Tensor,
    b: &Tensor,
    opts: &MatmulOpts,
    mut flags: u32,
    variant: Variant,
    out: &Tensor,
) -> Result<()> {
    let (m, n, k) = (plan.m, plan.n, plan.k);
    flags |= opts.trans_a as u32 | (opts.trans_b as u32) << 1;
    let mut params = StridedParams {
        m: m as u32,
        n: n as u32,
        k: k as u32,
        flags,
        a_batch: if plan.a_batched { (m * k) as u32 } else { 0 },
        b_batch: if plan.b_batched { (k * n) as u32 } else { 0 },
        c_batch: (m * n) as u32,
        batch_base: 0,
    };
    let (kernel, tile) = match variant {
        Variant::Naive => (&NAIVE, 8),
        _ => (&TILED, 64),
    };
    let bias = opts.bias.map(|t| t.buffer()).unwrap_or(a.buffer());
    dispatch_batches(
        a.ctx(),
        &plan.label,
        kernel,
        &mut params,
        &[a.buffer(), b.buffer(), out.buffer(), bias],
        [n.div_ceil(tile) as u32, m.div_ceil(tile) as u32],
        plan.batches,
    )
}

/// Register-tiled kernels: operands as row-major vec4 rows, packed first
/// unless they already are.
fn launch_register(
    plan: &Plan,
    a: &Tensor,
    b: &Tensor,
    opts: &MatmulOpts,
    flags: u32,
    variant: Variant,
    out: &Tensor,
) -> Result<()> {
    let (m, n, k) = (plan.m, plan.n, plan.k);
    let kp = k.next_multiple_of(4);
    let a_batches = if plan.a_batched { plan.batches } else { 1 };
    let b_batches = if plan.b_batched { plan.batches } else { 1 };
    // A: [m, kp] rows. Used in place when row-major with K a multiple of 4.
    let a_packed;
    let a_op = if !opts.trans_a && k == kp {
        a
    } else {
        a_packed = pack(
            &plan.label,
            a,
            a_batches,
            [m, k],
            [m, kp / 4],
            opts.trans_a,
            PackLayout::Rows,
        )?;
        &a_packed
    };
    // B: [kp, n4 * 4] rows, zero rows past K so padded columns of A meet zeros.
    let n4 = n.div_ceil(4);
    let b_packed;
    let b_op = if !opts.trans_b && k == kp && n % 4 == 0 {
        b
    } else {
        b_packed = pack(
            &plan.label,
            b,
            b_batches,
            [k, n],
            [kp, n4],
            opts.trans_b,
            PackLayout::Rows,
        )?;
        &b_packed
    };
    let mut params = PackedParams {
        m: m as u32,
        n: n as u32,
        kp: kp as u32,
        flags,
        a_batch: if plan.a_batched {
            (m * kp / 4) as u32
        } else {
            0
        },
        b_batch: if plan.b_batched { (kp * n4) as u32 } else { 0 },
        c_batch: (m * n) as u32,
        batch_base: 0,
        lda4: (kp / 4) as u32,
        ldb4: n4 as u32,
        _pad0: 0,
        _pad1: 0,
    };
    // Rows per workgroup: the subgroup kernel's 32-row tile loads less per
    // flop; its 16-row tile wastes less work when M is small.
    let (kernel, tile_m) = match variant {
        Variant::RegisterSubgroup if m > 16 => (&SUBGROUP_32, 32),
        Variant::RegisterSubgroup | Variant::Blocked => (&SUBGROUP_16, 16),
        _ => (&REGISTER, 16),
    };
    let bias = opts.bias.map(|t| t.buffer()).unwrap_or(a_op.buffer());
    dispatch_batches(
        a.ctx(),
        &plan.label,
        kernel,
        &mut params,
        &[a_op.buffer(), b_op.buffer(), out.buffer(), bias],
        [n4.div_ceil(REG_TILE_N4) as u32, m.div_ceil(tile_m) as u32],
        plan.batches,
    )
}

/// Whether the blocked kernel's packing of both operands costs less than its
/// faster loads save; where it does not, the automatic choice is the
/// row-major subgroup kernel. Measured on lavapipe (docs/performance.md, change 9):
/// packing an operand costs about one element-wise pass over it, and the
/// kernel is ~10% faster, so the output and K must both be large.
fn blocks_pay(plan: &Plan) -> bool {
    plan.m >= 128 && plan.n >= 256 && plan.k >= 256
}

/// The blocked kernel (v3): A and B packed in 4 x 4 blocks, so a lane loads
/// one block of each per 4-k step.
fn launch_blocked(
    plan: &Plan,
    a: &Tensor,
    b: &Tensor,
    opts: &MatmulOpts,
    flags: u32,
    out: &Tensor,
) -> Result<()> {
    let (m, n, k) = (plan.m, plan.n, plan.k);
    let k4 = k.div_ceil(4);
    let n4 = n.div_ceil(4);
    let tiles = m.div_ceil(32);
    let a_batches = if plan.a_batched { plan.batches } else { 1 };
    let b_batches = if plan.b_batched { plan.batches } else { 1 };
    let a_blocks = pack(
        &plan.label,
        a,
        a_batches,
        [m, k],
        [tiles * 32, k4],
        opts.trans_a,
        PackLayout::BlocksA,
    )?;
    let b_blocks = pack(
        &plan.label,
        b,
        b_batches,
        [k, n],
        [k4 * 4, n4],
        opts.trans_b,
        PackLayout::BlocksB,
    )?;
    let mut params = PackedParams {
        m: m as u32,
        n: n as u32,
        kp: (k4 * 4) as u32,
        flags,
        a_batch: if plan.a_batched {
            (tiles * 8 * k4) as u32
        } else {
            0
        },
        b_batch: if plan.b_batched { (k4 * n4) as u32 } else { 0 },
        c_batch: (m * n) as u32,
        batch_base: 0,
        lda4: k4 as u32,
        ldb4: n4 as u32,
        _pad0: 0,
        _pad1: 0,
    };
    let bias = opts.bias.map(|t| t.buffer()).unwrap_or(a_blocks.buffer());
    dispatch_batches(
        a.ctx(),
        &plan.label,
        &BLOCKED_32,
        &mut params,
        &[a_blocks.buffer(), b_blocks.buffer(), out.buffer(), bias],
        [n4.div_ceil(REG_TILE_N4) as u32, tiles as u32],
        plan.batches,
    )
}

/// The layout an operand is packed into (`kernels/matmul_pack.wgsl`):
/// row-major vec4 rows for the register kernels, or the blocked kernel's
/// 4 x 4 blocks, which for A follow the broadcast rows of a 32-row tile and
/// for B the 4 k rows of 4 columns.
#[derive(Clone, Copy, PartialEq, Eq)]
enum PackLayout {
    Rows,
    BlocksA,
    BlocksB,
}

/// Copies `batches` matrices of logical shape `shape` = [rows, cols] (stored
/// as [cols, rows] when `transposed`) into `layout`, `padded` = [rows_p,
/// cols4] (rows_p a multiple of 32 for A's blocks, of 4 for B's), zero past
/// [rows, cols].
fn pack(
    label: &str,
    src: &Tensor,
    batches: usize,
    shape: [usize; 2],
    padded: [usize; 2],
    transposed: bool,
    layout: PackLayout,
) -> Result<Tensor> {
    // A frozen weight (diffusion sampling) is packed once per scope.
    let key = [
        crate::runtime::frozen::DERIVED_PACK,
        batches,
        shape[0],
        shape[1],
        padded[0],
        padded[1],
        transposed as usize,
        layout as usize,
    ];
    src.ctx().derived_from_frozen(src, key, || {
        let ctx = src.ctx();
        let [rows, cols] = shape;
        let [rows_p, cols4] = padded;
        let dst = Tensor::empty(ctx, &[batches, rows_p, cols4 * 4], DType::F32);
        let per_batch = rows_p * cols4;
        let mut flags = transposed as u32;
        let (kernel, invocations) = match layout {
            // v2 moves 4 x 4 blocks of a transposed source with whole vec4 rows.
            PackLayout::Rows if transposed && rows.is_multiple_of(4) && rows_p == rows => {
                (&PACK_T4, rows / 4 * cols4)
            }
            PackLayout::Rows => (&PACK, per_batch),
            _ => {
                // Whole vec4 loads: row-major rows of 4k floats, or (B) stored
                // columns of 4k floats; a transposed A with M % 4 == 0 takes 4
                // lanes' blocks per invocation.
                let a = layout == PackLayout::BlocksA;
                let rows_vec4 = !transposed && cols.is_multiple_of(4);
                let cols_vec4 = transposed && !a && rows.is_multiple_of(4);
                flags |= (a as u32) << 1 | (rows_vec4 as u32) << 2;
                if rows_vec4 || cols_vec4 {
                    (&PACK_BLOCKS, per_batch / 4)
                } else if transposed && a && rows.is_multiple_of(4) {
                    (&PACK_BLOCKS_A_T4, per_batch / 16)
                } else {
                    (&PACK_BLOCKS_SCALAR, per_batch / 4)
                }
            }
        };
        let mut params = PackParams {
            rows: rows as u32,
            cols: cols as u32,
            rows_p: rows_p as u32,
            cols4: cols4 as u32,
            flags,
            src_batch: (rows * cols) as u32,
            dst_batch: per_batch as u32,
            batch_base: 0,
        };
        let [gx, gy, _] = grid_1d(invocations.div_ceil(64) as u32);
        dispatch_batches(
            ctx,
            &format!("{label}: packing an operand"),
            kernel,
            &mut params,
            &[src.buffer(), dst.buffer()],
            [gx, gy],
            batches,
        )?;
        Ok(dst)
    })
}

/// `latentact kernel run matmul` (registered in the op table, src/op_table.rs).
pub const MATMUL_OP: KernelOp = KernelOp {
    name: "matmul",
    about: "y = act(op(a) @ op(b) + bias), batched; inputs a [..,M,K], b [..,K,N] or [K,N], optional bias [N]; \
            attrs trans_a, trans_b (bools), activation=none|relu|gelu|sigmoid|tanh, variant=auto|naive|tiled|register|subgroup|blocked",
    run: |inp, attrs| {
        let act_name = attrs.str_or("activation", "none");
        let activation = Activation::parse(act_name).ok_or_else(|| {
            shape_err("matmul", format!("unknown activation {act_name:?} (none|relu|gelu|sigmoid|tanh)"))
        })?;
        let opts = MatmulOpts {
            trans_a: attrs.bool("trans_a")?,
            trans_b: attrs.bool("trans_b")?,
            bias: inp.opt("bias"),
            activation,
        };
        let a = inp.get("matmul", "a")?;
        let b = inp.get("matmul", "b")?;
        let y = match attrs.str_or("variant", "auto") {
            "auto" => matmul(a, b, &opts)?,
            name => {
                let variant = Variant::parse(name).ok_or_else(|| {
                    shape_err("matmul", format!("unknown variant {name:?} (auto|naive|tiled|register|subgroup|blocked)"))
                })?;
                matmul_with(a, b, &opts, variant)?
            }
        };
        Ok(vec![("y".into(), y)])
    },
};

/// Square products at 256, 512 and 1024 with the adapter's default variant,
/// and the naive baseline where it finishes in reasonable time (on lavapipe
/// it runs at a few hundred MFLOP/s: 1024^3 would take seconds per run).
pub fn bench_cases(
    ctx: &std::sync::Arc<crate::runtime::Context>,
) -> Result<Vec<crate::ops::BenchCase>> {
    // The forced variant (bench --variant matmul=...) replaces the default;
    // the naive baseline stays, unless it is the one forced.
    let default = MATMUL.pick(ctx, "matmul", None, |_| true, || Variant::auto(ctx))?;
    let mut configs: Vec<(Variant, usize)> = [256, 512, 1024].map(|s| (default, s)).to_vec();
    // v2 beside v3, so a sitting gives their ratio.
    if default == Variant::Blocked {
        configs.push((Variant::RegisterSubgroup, 1024));
    }
    if default != Variant::Naive {
        configs.push((Variant::Naive, 256));
        configs.push((Variant::Naive, 512));
        if ctx.kind == AdapterKind::Gpu {
            configs.push((Variant::Naive, 1024));
        }
    }
    let mut cases = Vec::new();
    for (variant, s) in configs {
        let data: Vec<f32> = (0..s * s)
            .map(|i| ((i * 7919) % 2003) as f32 / 2003.0 - 0.5)
            .collect();
        let a = Tensor::from_slice(ctx, &data, &[s, s])?;
        let b = Tensor::from_slice(ctx, &data, &[s, s])?;
        cases.push(crate::ops::BenchCase {
            name: format!("matmul/{}", variant.name()),
            shape: vec![s, s, s],
            flops: Some(2.0 * (s * s * s) as f64),
            bytes: None,
            run: Box::new(move || matmul_with(&a, &b, &MatmulOpts::default(), variant).map(|_| ())),
        });
    }
    Ok(cases)
}
