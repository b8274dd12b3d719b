//! MANO linear blend skinning (SPEC §3) on the device: `ManoModel` holds the
//! model arrays (host copies and device layouts), `lbs` skins a batch of
//! poses, `keypoints21` gathers the OpenPose keypoints.
//!
//! Two dispatches per batch on GPUs (see `kernels/lbs.wgsl`): `chain` (one
//! invocation per batch item: rest joints, Rodrigues, kinematic chain, A
//! matrices, pose features) and `skin` (one invocation per vertex and batch
//! item). On CPU adapters (`SkinKernel::Blocked`) a matmul of the pose
//! features with the posedirs sits between them (`pose_blend`) and
//! `skin_blocked` skins 4 × 4 blocks. lbs [960, 778, 3] on llvmpipe, one
//! sitting (docs/performance.md, change 4): `skin_blocked` v2 307 ms, v3
//! 167 ms plus 77 ms of matmul.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::ops::registry::KernelOp;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, AdapterKind, Context, DType, HostTensor, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("lbs.wgsl");

crate::params! {
    /// Parameters of `chain` (`kernels/lbs.wgsl`).
    pub(crate) struct ChainParams = ChainParams {
        batch: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
        // Parent of each joint (joint 0's entry is unused).
        parents: [u32; 16],
    }
}

crate::params! {
    /// Parameters of the per-vertex kernels, forward and backward
    /// (`kernels/common/mano_blend.wgsl`).
    pub(crate) struct VertexParams = VertexParams {
        n: u32,
        num_verts: u32,
        _pad0: u32,
        _pad1: u32,
    }
}

crate::params! {
    /// Parameters of the keypoint gathers, forward and backward
    /// (`kernels/common/mano_keypoints.wgsl`).
    pub(crate) struct KeypointParams = KeypointParams {
        // Invocations: batch * 21 (forward), batch * (num_verts + 16) (backward).
        n: u32,
        num_verts: u32,
        _pad0: u32,
        _pad1: u32,
        // Source of keypoint k: joint k if < 16, else vertex k - 16 (21 used).
        source: [u32; 24],
    }
}

const CHAIN: Kernel<ChainParams> = Kernel::new(SOURCE, "chain");
const SKIN: Kernel<VertexParams> = Kernel::new(SOURCE, "skin");
const SKIN_BLOCKED: Kernel<VertexParams> = Kernel::new(SOURCE, "skin_blocked");
const KEYPOINTS21: Kernel<KeypointParams> = Kernel::new(SOURCE, "keypoints21");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    CHAIN.info(),
    SKIN.info(),
    SKIN_BLOCKED.info(),
    KEYPOINTS21.info(),
];

/// The parents as the chain kernels' uniform holds them (the root's -1 as 0).
pub(crate) fn parents_param(parents: &[i64]) -> [u32; 16] {
    let mut out = [0; 16];
    for (o, &p) in out.iter_mut().zip(parents) {
        *o = p.max(0) as u32;
    }
    out
}

/// The keypoint kernels' `source` table for `fingertips` (21 used, padded to 24).
pub(crate) fn keypoint_sources(fingertips: &[u32; 5]) -> [u32; 24] {
    let mut out = [0; 24];
    for (o, &k) in out.iter_mut().zip(OPENPOSE_ORDER.iter()) {
        *o = if k < NUM_JOINTS {
            k as u32
        } else {
            NUM_JOINTS as u32 + fingertips[k - NUM_JOINTS]
        };
    }
    out
}

/// Vertices of the MANO mesh.
pub const NUM_VERTS: usize = 778;
/// Joints of the MANO skeleton.
pub const NUM_JOINTS: usize = 16;
/// Shape coefficients (betas).
pub const NUM_BETAS: usize = 10;
/// (R_j − I) of the 15 non-root joints.
pub const NUM_POSE_FEATURES: usize = 135;
/// Axis-angle per joint: 3 global orientation + 15 × 3 fingers.
pub const POSE_DIM: usize = 48;
/// Pose features padded to whole vec4s for the kernels.
const PADDED_FEATURES: usize = 136;

/// MANO's kinematic tree: wrist, index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3.
pub const MANO_PARENTS: [i64; NUM_JOINTS] = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14];
/// Fingertip vertices of the official MANO right hand: thumb, index, middle, ring, pinky.
pub const MANO_FINGERTIPS: [u32; 5] = [745, 317, 444, 556, 673];
/// OpenPose order of [16 joints, 5 fingertips].
pub const OPENPOSE_ORDER: [usize; 21] = [
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
];

/// The model arrays on the host, in MANO's own row-major layouts.
#[derive(Clone, Debug, PartialEq)]
pub struct ManoArrays {
    /// [778, 3], metres.
    pub v_template: Vec<f32>,
    /// [778, 3, 10]
    pub shapedirs: Vec<f32>,
    /// [778, 3, 135]
    pub posedirs: Vec<f32>,
    /// [16, 778], dense.
    pub j_regressor: Vec<f32>,
    /// [778, 16]
    pub weights: Vec<f32>,
    /// `[16]`; the root's parent is −1, every other parent precedes its child.
    pub parents: Vec<i64>,
}

/// The MANO key, expected shape and length of each float array.
const ARRAY_SHAPES: [(&str, &[usize]); 5] = [
    ("v_template", &[NUM_VERTS, 3]),
    ("shapedirs", &[NUM_VERTS, 3, NUM_BETAS]),
    ("posedirs", &[NUM_VERTS, 3, NUM_POSE_FEATURES]),
    ("J_regressor", &[NUM_JOINTS, NUM_VERTS]),
    ("weights", &[NUM_VERTS, NUM_JOINTS]),
];

impl ManoArrays {
    fn float_arrays(&self) -> [&Vec<f32>; 5] {
        [
            &self.v_template,
            &self.shapedirs,
            &self.posedirs,
            &self.j_regressor,
            &self.weights,
        ]
    }

    /// Checks every length and the kinematic tree.
    pub fn validate(&self) -> Result<()> {
        for ((name, shape), data) in ARRAY_SHAPES.iter().zip(self.float_arrays()) {
            let want: usize = shape.iter().product();
            if data.len() != want {
                return Err(shape_err(
                    "MANO model",
                    format!(
                        "{name} has {} values, expected shape {shape:?} ({want} values)",
                        data.len()
                    ),
                ));
            }
        }
        if self.parents.len() != NUM_JOINTS {
            return Err(shape_err(
                "MANO model",
                format!(
                    "kintree_parents has {} entries, expected [{NUM_JOINTS}]",
                    self.parents.len()
                ),
            ));
        }
        for (j, &p) in self.parents.iter().enumerate() {
            let ok = if j == 0 {
                p == -1
            } else {
                p >= 0 && (p as usize) < j
            };
            if !ok {
                return Err(shape_err(
                    "MANO model",
                    format!(
                        "kintree_parents {:?}: joint {j} has parent {p}; the root must have -1 \
                         and every other joint a parent with a smaller index",
                        self.parents
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Builds the arrays from tensors named with MANO's keys (`v_template`,
    /// `shapedirs`, `posedirs`, `J_regressor`, `weights`, `kintree_parents`),
    /// checking each shape. Parents may be u32 (root 4294967295, as in MANO's
    /// kintree_table) or f32 (root −1).
    pub fn from_named(tensors: &BTreeMap<String, HostTensor>) -> Result<ManoArrays> {
        let get = |name: &str| {
            tensors.get(name).ok_or_else(|| {
                let have: Vec<&str> = tensors.keys().map(|k| k.as_str()).collect();
                shape_err(
                    "MANO model",
                    format!("tensor {name:?} is missing (have {have:?})"),
                )
            })
        };
        let mut floats = Vec::new();
        for (name, shape) in ARRAY_SHAPES {
            match get(name)? {
                HostTensor::F32 { shape: s, data } if s == shape => floats.push(data.clone()),
                t => {
                    return Err(shape_err(
                        "MANO model",
                        format!(
                            "{name} is {:?} of shape {:?}, expected f32 {shape:?}",
                            dtype_name(t),
                            t.shape()
                        ),
                    ))
                }
            }
        }
        let parents_t = get("kintree_parents")?;
        if parents_t.shape() != [NUM_JOINTS] {
            return Err(shape_err(
                "MANO model",
                format!(
                    "kintree_parents has shape {:?}, expected [{NUM_JOINTS}]",
                    parents_t.shape()
                ),
            ));
        }
        let parents = match parents_t {
            HostTensor::U32 { data, .. } => data.iter().map(|&p| p as i32 as i64).collect(),
            HostTensor::F32 { data, .. } => data.iter().map(|&p| p as i64).collect(),
        };
        let mut it = floats.into_iter();
        let arrays = ManoArrays {
            v_template: it.next().unwrap(),
            shapedirs: it.next().unwrap(),
            posedirs: it.next().unwrap(),
            j_regressor: it.next().unwrap(),
            weights: it.next().unwrap(),
            parents,
        };
        arrays.validate()?;
        Ok(arrays)
    }
}

fn dtype_name(t: &HostTensor) -> &'static str {
    match t {
        HostTensor::F32 { .. } => "f32",
        HostTensor::U32 { .. } => "u32",
    }
}

/// A MANO model ready for the kernels: the host arrays, the regressed rest
/// joints, and device copies in the layouts the kernels read.
pub struct ManoModel {
    /// The host arrays the model was built from.
    pub arrays: ManoArrays,
    /// J_regressor·v_template, [16, 3] (computed in f64).
    pub j_template: Vec<f32>,
    /// J_regressor·shapedirs, [16, 3, 10] (computed in f64).
    pub j_shapedirs: Vec<f32>,
    /// [1 + 10][16] vec4: j_template, then j_shapedirs per beta.
    pub(crate) jblend: Tensor,
    /// [1 + 10][778] vec4: v_template, then shapedirs per beta.
    pub(crate) shape_blend: Tensor,
    /// [136][778] vec4: posedirs per pose feature (the last row zero).
    pub(crate) posedirs: Tensor,
    /// [136, BLEND_WIDTH]: the posedirs as xyz rows (vertex-major, zero
    /// padded), the B operand of the blocked kernels' pose blend.
    pub(crate) posedirs_rows: Tensor,
    /// [BLEND_WIDTH, 136]: `posedirs_rows` transposed, the B operand of
    /// d feature = d v_posed · posedirsᵀ in the blocked backward.
    pub(crate) posedirs_t: Tensor,
    /// [778, 16]
    pub(crate) weights: Tensor,
}

impl ManoModel {
    /// Validates `arrays` and uploads them in the kernels' layouts.
    pub fn new(ctx: &Arc<Context>, arrays: ManoArrays) -> Result<ManoModel> {
        arrays.validate()?;
        let (nv, nj, nb, nf) = (NUM_VERTS, NUM_JOINTS, NUM_BETAS, NUM_POSE_FEATURES);
        let reg = &arrays.j_regressor;
        let regress = |f: &dyn Fn(usize) -> f32, j: usize| -> f32 {
            (0..nv)
                .map(|v| reg[j * nv + v] as f64 * f(v) as f64)
                .sum::<f64>() as f32
        };
        let mut j_template = vec![0.0; nj * 3];
        let mut j_shapedirs = vec![0.0; nj * 3 * nb];
        for j in 0..nj {
            for c in 0..3 {
                j_template[j * 3 + c] = regress(&|v| arrays.v_template[v * 3 + c], j);
                for l in 0..nb {
                    j_shapedirs[(j * 3 + c) * nb + l] =
                        regress(&|v| arrays.shapedirs[(v * 3 + c) * nb + l], j);
                }
            }
        }
        // Component-major vec4 layouts: neighbouring vertices are neighbouring vec4s.
        let mut jblend = vec![0.0f32; (1 + nb) * nj * 4];
        let mut shape_blend = vec![0.0f32; (1 + nb) * nv * 4];
        let mut posedirs = vec![0.0f32; PADDED_FEATURES * nv * 4];
        for c in 0..3 {
            for j in 0..nj {
                jblend[j * 4 + c] = j_template[j * 3 + c];
                for l in 0..nb {
                    jblend[((1 + l) * nj + j) * 4 + c] = j_shapedirs[(j * 3 + c) * nb + l];
                }
            }
            for v in 0..nv {
                shape_blend[v * 4 + c] = arrays.v_template[v * 3 + c];
                for l in 0..nb {
                    shape_blend[((1 + l) * nv + v) * 4 + c] =
                        arrays.shapedirs[(v * 3 + c) * nb + l];
                }
                for k in 0..nf {
                    posedirs[(k * nv + v) * 4 + c] = arrays.posedirs[(v * 3 + c) * nf + k];
                }
            }
        }
        let (rows, cols) = (PADDED_FEATURES, BLEND_WIDTH);
        let mut posedirs_rows = vec![0.0f32; rows * cols];
        let mut posedirs_t = vec![0.0f32; rows * cols];
        for k in 0..nf {
            for e in 0..nv * 3 {
                let d = arrays.posedirs[e * nf + k];
                posedirs_rows[k * cols + e] = d;
                posedirs_t[e * rows + k] = d;
            }
        }
        Ok(ManoModel {
            jblend: Tensor::from_slice(ctx, &jblend, &[1 + nb, nj, 4])?,
            posedirs_rows: Tensor::from_slice(ctx, &posedirs_rows, &[rows, cols])?,
            posedirs_t: Tensor::from_slice(ctx, &posedirs_t, &[cols, rows])?,
            shape_blend: Tensor::from_slice(ctx, &shape_blend, &[1 + nb, nv, 4])?,
            posedirs: Tensor::from_slice(ctx, &posedirs, &[PADDED_FEATURES, nv, 4])?,
            weights: Tensor::from_slice(ctx, &arrays.weights, &[nv, nj])?,
            j_template,
            j_shapedirs,
            arrays,
        })
    }

    /// Skins a batch; see `lbs`.
    pub fn forward(&self, pose: &Tensor, betas: &Tensor, trans: &Tensor) -> Result<ManoOutput> {
        lbs(self, pose, betas, trans)
    }
}

/// Skinned vertices [B, 778, 3] and posed joints [B, 16, 3], both in metres
/// and shifted by trans.
pub struct ManoOutput {
    /// [B, 778, 3].
    pub vertices: Tensor,
    /// [B, 16, 3].
    pub joints: Tensor,
    /// What the backward would otherwise recompute.
    pub(crate) saved: LbsSaved,
}

/// The forward's intermediates that the backward reuses: the joint
/// transforms A [B, 16, 3, 4], the pose features [B, 136] and, from the
/// blocked kernel, the pose blend [B, 2336].
#[derive(Clone, Debug)]
pub(crate) struct LbsSaved {
    pub(crate) a: Tensor,
    pub(crate) feat: Tensor,
    pub(crate) blend: Option<Tensor>,
}

/// Which per-vertex kernel skins the mesh (both compute the same values).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkinKernel {
    /// `skin`: one vertex of one batch item per invocation (GPUs).
    PerVertex,
    /// `skin_blocked`: 4 batch items × 4 vertices per invocation, the pose
    /// blend from a matmul (`pose_blend`; CPU adapters).
    Blocked,
}

impl SkinKernel {
    /// `Blocked` on CPU adapters, `PerVertex` on GPUs.
    pub fn for_adapter(ctx: &Context) -> SkinKernel {
        match ctx.kind {
            AdapterKind::Cpu => SkinKernel::Blocked,
            AdapterKind::Gpu => SkinKernel::PerVertex,
        }
    }
}

/// MANO forward for `pose` [B, 48] axis-angle (3 global + 15 × 3),
/// `betas` [B, 10] and `trans` [B, 3]: trans is added to vertices and joints
/// at the end, as manopth/smplx do.
pub fn lbs(model: &ManoModel, pose: &Tensor, betas: &Tensor, trans: &Tensor) -> Result<ManoOutput> {
    lbs_with(
        model,
        pose,
        betas,
        trans,
        SkinKernel::for_adapter(pose.ctx()),
    )
}

/// `lbs` with an explicit choice of the per-vertex kernel.
pub fn lbs_with(
    model: &ManoModel,
    pose: &Tensor,
    betas: &Tensor,
    trans: &Tensor,
    kernel: SkinKernel,
) -> Result<ManoOutput> {
    let batch = pose.shape().first().copied().unwrap_or(0);
    let label = format!(
        "lbs pose {:?} betas {:?} trans {:?}",
        pose.shape(),
        betas.shape(),
        trans.shape()
    );
    for (name, t, width) in [
        ("pose", pose, POSE_DIM),
        ("betas", betas, NUM_BETAS),
        ("trans", trans, 3),
    ] {
        t.expect_dtype(&label, name, DType::F32)?;
        if t.shape() != [batch, width] {
            return Err(shape_err(
                &label,
                format!(
                    "{name} {:?} must be [B, {width}] with B = {batch} (from pose)",
                    t.shape()
                ),
            ));
        }
    }
    let ctx = pose.ctx();
    let vertex_bytes = (batch * NUM_VERTS * 3 * 4) as u64;
    let max_binding = ctx.limits.max_storage_buffer_binding_size;
    if vertex_bytes > max_binding || batch * NUM_VERTS * 3 > u32::MAX as usize {
        return Err(shape_err(
            &label,
            format!(
                "vertices [{batch}, {NUM_VERTS}, 3] need {vertex_bytes} bytes, over this adapter's \
                 storage binding limit of {max_binding} bytes: split the batch"
            ),
        ));
    }
    let a = Tensor::empty(ctx, &[batch, NUM_JOINTS, 3, 4], DType::F32);
    let feat = Tensor::empty(ctx, &[batch, PADDED_FEATURES], DType::F32);
    let joints = Tensor::empty(ctx, &[batch, NUM_JOINTS, 3], DType::F32);
    let vertices = Tensor::empty(ctx, &[batch, NUM_VERTS, 3], DType::F32);

    let params = ChainParams {
        batch: batch as u32,
        parents: parents_param(&model.arrays.parents),
        ..Default::default()
    };
    ctx.launch(&CHAIN)
        .label(&label)
        .params(&params)
        .bind(&[
            pose.buffer(),
            betas.buffer(),
            trans.buffer(),
            model.jblend.buffer(),
            a.buffer(),
            feat.buffer(),
            joints.buffer(),
        ])
        .grid(grid_1d((batch as u32).div_ceil(64)))?;
    let n = (batch * NUM_VERTS) as u32;
    let blend = match kernel {
        SkinKernel::PerVertex => vertex_stage(
            ctx,
            &SKIN,
            &label,
            n,
            &[
                model.shape_blend.buffer(),
                model.posedirs.buffer(),
                model.weights.buffer(),
                betas.buffer(),
                trans.buffer(),
                a.buffer(),
                feat.buffer(),
                vertices.buffer(),
            ],
            n.div_ceil(256),
        )
        .map(|()| None)?,
        SkinKernel::Blocked => {
            let blend = pose_blend(model, &feat)?;
            vertex_stage(
                ctx,
                &SKIN_BLOCKED,
                &label,
                n,
                &[
                    model.shape_blend.buffer(),
                    blend.buffer(),
                    model.weights.buffer(),
                    betas.buffer(),
                    trans.buffer(),
                    a.buffer(),
                    vertices.buffer(),
                ],
                blocks_of(batch).div_ceil(64),
            )?;
            Some(blend)
        }
    };
    Ok(ManoOutput {
        vertices,
        joints,
        saved: LbsSaved { a, feat, blend },
    })
}

/// 4 × 4 blocks of (batch item, vertex) that the blocked kernels cover.
pub(crate) fn blocks_of(batch: usize) -> u32 {
    (batch.div_ceil(4) * NUM_VERTS.div_ceil(4)) as u32
}

/// Records one per-vertex stage of the skinning or its backward: `n` is the
/// kernel's invocation count (or batch), `buffers` its bindings from 1 on.
pub(crate) fn vertex_stage(
    ctx: &Context,
    kernel: &Kernel<VertexParams>,
    label: &str,
    n: u32,
    buffers: &[&wgpu::Buffer],
    workgroups: u32,
) -> Result<()> {
    ctx.launch(kernel)
        .label(label)
        .params(&VertexParams {
            n,
            num_verts: NUM_VERTS as u32,
            _pad0: 0,
            _pad1: 0,
        })
        .bind(buffers)
        .grid(grid_1d(workgroups))
}

/// Columns of the blocked kernels' pose blend: 778 xyz triples, padded to a
/// whole vec4 so that the matmul reads its operand in place.
pub(crate) const BLEND_WIDTH: usize = (NUM_VERTS * 3).next_multiple_of(4);

/// The pose blend Σ_k feature_k posedirs_k [B, BLEND_WIDTH] (vertex v's xyz
/// at 3v) of pose features [B, 136]: one matmul, which the blocked kernels
/// read instead of summing the 135 directions per vertex themselves.
pub(crate) fn pose_blend(model: &ManoModel, features: &Tensor) -> Result<Tensor> {
    crate::ops::matmul::mm(features, &model.posedirs_rows)
}

/// The 21 OpenPose keypoints [B, 21, 3]: the fingertip vertices (thumb,
/// index, middle, ring, pinky; `MANO_FINGERTIPS` for the official model) are
/// appended to the 16 joints, then reordered with `OPENPOSE_ORDER`.
pub fn keypoints21(vertices: &Tensor, joints: &Tensor, fingertips: &[u32; 5]) -> Result<Tensor> {
    let label = format!(
        "keypoints21 vertices {:?} joints {:?} fingertips {fingertips:?}",
        vertices.shape(),
        joints.shape()
    );
    vertices.expect_dtype(&label, "vertices", DType::F32)?;
    joints.expect_dtype(&label, "joints", DType::F32)?;
    let vs = vertices.shape();
    if vs.len() != 3 || vs[2] != 3 || joints.shape() != [vs[0], NUM_JOINTS, 3] {
        return Err(shape_err(
            &label,
            "vertices must be [B, V, 3] and joints [B, 16, 3]",
        ));
    }
    let (batch, nv) = (vs[0], vs[1]);
    if let Some(&bad) = fingertips.iter().find(|&&v| v as usize >= nv) {
        return Err(shape_err(
            &label,
            format!("fingertip vertex {bad} is out of range for {nv} vertices"),
        ));
    }
    let n = (batch * 21) as u32;
    let params = KeypointParams {
        n,
        num_verts: nv as u32,
        source: keypoint_sources(fingertips),
        ..Default::default()
    };
    let out = Tensor::empty(vertices.ctx(), &[batch, 21, 3], DType::F32);
    vertices
        .ctx()
        .launch(&KEYPOINTS21)
        .label(&label)
        .params(&params)
        .bind(&[joints.buffer(), vertices.buffer(), out.buffer()])
        .grid(grid_1d(n.div_ceil(64)))?;
    Ok(out)
}

/// Fingertip ids from an optional u32 (or integral f32) tensor of 5.
pub(crate) fn fingertips_from(t: Option<&Tensor>) -> Result<[u32; 5]> {
    let Some(t) = t else {
        return Ok(MANO_FINGERTIPS);
    };
    let values: Vec<u32> = match t.dtype() {
        DType::U32 => t.to_vec_u32()?,
        DType::F32 => t.to_vec()?.iter().map(|&v| v as u32).collect(),
    };
    values.try_into().map_err(|v: Vec<u32>| {
        shape_err(
            "lbs",
            format!(
                "fingertips {:?} must hold 5 vertex ids (thumb, index, middle, ring, pinky), got {v:?}",
                t.shape()
            ),
        )
    })
}

/// `latentact kernel run lbs` (registered in the op table, src/op_table.rs).
pub const LBS_OP: KernelOp = KernelOp {
    name: "lbs",
    about: "MANO skinning; inputs pose [B,48], betas [B,10], trans [B,3], v_template, shapedirs, posedirs, J_regressor, weights, kintree_parents, optional fingertips [5] -> vertices, joints, keypoints21",
    run: |inp, _| {
        let model = model_from_inputs(&inp.ctx, |key| inp.get("lbs", key))?;
        let tips = fingertips_from(inp.opt("fingertips"))?;
        let out = model.forward(
            inp.get("lbs", "pose")?,
            inp.get("lbs", "betas")?,
            inp.get("lbs", "trans")?,
        )?;
        let kp = keypoints21(&out.vertices, &out.joints, &tips)?;
        Ok(vec![
            ("vertices".into(), out.vertices),
            ("joints".into(), out.joints),
            ("keypoints21".into(), kp),
        ])
    },
};

/// The MANO arrays a `kernel run lbs` file holds, named as in the MANO file.
pub const MANO_INPUTS: [&str; 6] = [
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_parents",
];

/// A model from the tensors `get` gives for the names of [`MANO_INPUTS`].
pub fn model_from_inputs<'a>(
    ctx: &Arc<Context>,
    get: impl Fn(&str) -> Result<&'a Tensor>,
) -> Result<ManoModel> {
    let mut named = BTreeMap::new();
    for key in MANO_INPUTS {
        named.insert(key.to_string(), HostTensor::from_device(get(key)?)?);
    }
    ManoModel::new(ctx, ManoArrays::from_named(&named)?)
}

/// A smooth, valid stand-in model for benchmarks (timing does not depend on
/// the values; the tests build their own random models).
fn bench_model(ctx: &Arc<Context>) -> Result<ManoModel> {
    let wave = |i: usize, s: f32| ((i as f32 * 0.618_034).fract() - 0.5) * s;
    let mut weights = vec![0.0; NUM_VERTS * NUM_JOINTS];
    for v in 0..NUM_VERTS {
        weights[v * NUM_JOINTS + v % NUM_JOINTS] = 0.75;
        weights[v * NUM_JOINTS + (v + 1) % NUM_JOINTS] = 0.25;
    }
    let mut j_regressor = vec![0.0; NUM_JOINTS * NUM_VERTS];
    for j in 0..NUM_JOINTS {
        for k in 0..4 {
            j_regressor[j * NUM_VERTS + (j * 48 + k * 7) % NUM_VERTS] = 0.25;
        }
    }
    ManoModel::new(
        ctx,
        ManoArrays {
            v_template: (0..NUM_VERTS * 3).map(|i| wave(i, 0.2)).collect(),
            shapedirs: (0..NUM_VERTS * 3 * NUM_BETAS)
                .map(|i| wave(i, 0.01))
                .collect(),
            posedirs: (0..NUM_VERTS * 3 * NUM_POSE_FEATURES)
                .map(|i| wave(i, 0.01))
                .collect(),
            j_regressor,
            weights,
            parents: MANO_PARENTS.to_vec(),
        },
    )
}

/// This family's benchmark cases (`latentact bench`).
pub fn bench_cases(ctx: &Arc<Context>) -> Result<Vec<crate::ops::BenchCase>> {
    let model = Arc::new(bench_model(ctx)?);
    let mut cases = Vec::new();
    // 15360 = 512 clips × 30 frames. Where [15360, 778, 3] does not fit one
    // storage binding (lavapipe's 128 MiB), it is skinned in equal chunks
    // that do, as the data engine and trainers must.
    let max_batch = (ctx.limits.max_storage_buffer_binding_size / (NUM_VERTS * 12) as u64) as usize;
    for batch in [960usize, 15360] {
        let chunks = batch.div_ceil(max_batch.max(1));
        let chunk = batch / chunks;
        let mut inputs = Vec::new();
        for c in 0..chunks {
            let rows = if c + 1 == chunks {
                batch - chunk * c
            } else {
                chunk
            };
            let pose: Vec<f32> = (0..rows * POSE_DIM)
                .map(|i| ((i as f32 * 0.37).sin()) * 0.5)
                .collect();
            inputs.push((
                Tensor::from_slice(ctx, &pose, &[rows, POSE_DIM])?,
                Tensor::full(ctx, 0.3, &[rows, NUM_BETAS]),
                Tensor::full(ctx, 0.1, &[rows, 3]),
            ));
        }
        let model = model.clone();
        // Per vertex: shape 2·3·10, pose 2·3·135, blend of A 2·12·16, apply 2·12.
        let per_vertex = (60 + 810 + 384 + 24) as f64;
        cases.push(crate::ops::BenchCase {
            name: if chunks > 1 {
                "lbs/chunked".into()
            } else {
                "lbs".into()
            },
            shape: vec![batch, NUM_VERTS, 3],
            flops: Some(per_vertex * (batch * NUM_VERTS) as f64),
            bytes: None,
            run: Box::new(move || {
                for (pose, betas, trans) in &inputs {
                    model.forward(pose, betas, trans)?;
                }
                Ok(())
            }),
        });
    }
    Ok(cases)
}
