//! Differentiable MANO skinning (SPEC §3): `mano_lbs` and `keypoints21` on
//! tape variables, and the launchers of their backward kernels
//! (kernels/lbs_backward.wgsl). The model arrays are constants.
//!
//! The forward is `ops::lbs`. Vertices and joints are recorded as two tape
//! nodes on the same inputs, each with the backward of its own output (the
//! gradient is linear in the upstream gradients, so the two add up at the
//! inputs): a loss on joints alone runs one per-batch dispatch, one on
//! vertices the four-stage pipeline, and an unused output costs nothing.

use std::sync::Arc;

use crate::autograd::Var;
use crate::ops::lbs::{
    blocks_of, keypoint_sources, keypoints21 as keypoints21_forward, lbs, parents_param,
    pose_blend, vertex_stage, KeypointParams, LbsSaved, ManoModel, SkinKernel, VertexParams,
    BLEND_WIDTH, NUM_BETAS, NUM_JOINTS, NUM_VERTS, POSE_DIM,
};
use crate::ops::matmul::mm;
use crate::runtime::kernel::{Kernel, KernelInfo, Source};
use crate::runtime::{grid_1d, shape_err, Context, DType, Result, Tensor};

const SOURCE: Source = crate::kernel_source!("lbs_backward.wgsl");

crate::params! {
    /// Parameters of `chain_forward` and `chain_backward`
    /// (`kernels/lbs_backward.wgsl`).
    pub(crate) struct ChainBackwardParams = ChainParams {
        batch: u32,
        // chain_backward: whether the reduced vertex gradients / dJo are bound.
        has_verts: u32,
        has_joints: u32,
        _pad: u32,
        // Parent of each joint (joint 0's entry is unused).
        parents: [u32; 16],
    }
}

const CHAIN_BACKWARD: Kernel<ChainBackwardParams> = Kernel::new(SOURCE, "chain_backward");
const CHAIN_FORWARD: Kernel<ChainBackwardParams> = Kernel::new(SOURCE, "chain_forward");
const VERTEX_GRADS: Kernel<VertexParams> = Kernel::new(SOURCE, "vertex_grads");
const VERTEX_GRADS_BLOCKED: Kernel<VertexParams> = Kernel::new(SOURCE, "vertex_grads_blocked");
const REDUCE: Kernel<VertexParams> = Kernel::new(SOURCE, "reduce");
const REDUCE_BLOCKED: Kernel<VertexParams> = Kernel::new(SOURCE, "reduce_blocked");
const KEYPOINTS21_BACKWARD: Kernel<KeypointParams> = Kernel::new(SOURCE, "keypoints21_backward");

/// This file's kernels, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[
    CHAIN_BACKWARD.info(),
    CHAIN_FORWARD.info(),
    VERTEX_GRADS.info(),
    VERTEX_GRADS_BLOCKED.info(),
    REDUCE.info(),
    REDUCE_BLOCKED.info(),
    KEYPOINTS21_BACKWARD.info(),
];

/// Pose features padded to whole vec4s, as the kernels read them.
const PADDED_FEATURES: usize = 136;
/// vec4s per batch item of `reduce`'s output (see the kernel header).
const REDUCED_VEC4S: usize = 86;
/// Invocations per batch item of `reduce`: 16 dA, 34 feature and 3 beta
/// quads, one Σ dV.
const REDUCE_TASKS: usize = 54;
/// Invocations per 4 batch items of `reduce_blocked`: 16 (item, joint quad)
/// dA, 34 feature and 3 beta quads.
const REDUCE_BLOCKED_TASKS: usize = 53;

/// A `ManoModel` with the device layouts its backward reads (the forward's
/// own copies are private to `ops::lbs`). Cheap to clone.
#[derive(Clone)]
pub struct ManoGradModel {
    /// The forward's model: its device arrays serve the backward too.
    pub model: Arc<ManoModel>,
}

impl ManoGradModel {
    /// The skinning model whose backward runs on `model`'s device arrays.
    pub fn new(_ctx: &Arc<Context>, model: Arc<ManoModel>) -> Result<ManoGradModel> {
        Ok(ManoGradModel { model })
    }
}

/// Gradients w.r.t. the MANO inputs: pose [B, 48], betas [B, 10], trans [B, 3].
pub struct LbsGrads {
    /// Gradient of the axis-angle pose, [B, 48].
    pub pose: Tensor,
    /// Gradient of the shape coefficients, [B, 10].
    pub betas: Tensor,
    /// Gradient of the translation, [B, 3].
    pub trans: Tensor,
}

fn chain_params(
    batch: usize,
    model: &ManoModel,
    has_verts: bool,
    has_joints: bool,
) -> ChainBackwardParams {
    ChainBackwardParams {
        batch: batch as u32,
        has_verts: has_verts as u32,
        has_joints: has_joints as u32,
        _pad: 0,
        parents: parents_param(&model.arrays.parents),
    }
}

/// Backward of `ops::lbs::lbs` at (pose, betas) for upstream gradients of the
/// vertices [B, 778, 3] and/or joints [B, 16, 3] (None = zero). The result
/// does not depend on trans.
pub fn lbs_backward(
    model: &ManoGradModel,
    pose: &Tensor,
    betas: &Tensor,
    d_vertices: Option<&Tensor>,
    d_joints: Option<&Tensor>,
) -> Result<LbsGrads> {
    let kernel = SkinKernel::for_adapter(pose.ctx());
    lbs_backward_with(model, pose, betas, d_vertices, d_joints, kernel)
}

/// `lbs_backward` with an explicit choice of the per-vertex and reduce
/// kernels: `PerVertex` runs v1 (GPUs), `Blocked` v2 (CPU adapters).
pub fn lbs_backward_with(
    model: &ManoGradModel,
    pose: &Tensor,
    betas: &Tensor,
    d_vertices: Option<&Tensor>,
    d_joints: Option<&Tensor>,
    kernel: SkinKernel,
) -> Result<LbsGrads> {
    lbs_backward_saved(model, pose, betas, d_vertices, d_joints, kernel, None)
}

/// `lbs_backward_with` reusing the forward's A, pose features and pose
/// blend (`saved`, from the same pose and betas) instead of recomputing them.
fn lbs_backward_saved(
    model: &ManoGradModel,
    pose: &Tensor,
    betas: &Tensor,
    d_vertices: Option<&Tensor>,
    d_joints: Option<&Tensor>,
    kernel: SkinKernel,
    saved: Option<&LbsSaved>,
) -> Result<LbsGrads> {
    let batch = pose.shape().first().copied().unwrap_or(0);
    let label = format!(
        "lbs backward pose {:?} betas {:?} d_vertices {:?} d_joints {:?}",
        pose.shape(),
        betas.shape(),
        d_vertices.map(|t| t.shape()),
        d_joints.map(|t| t.shape())
    );
    let checks = [
        ("pose", Some(pose), vec![batch, POSE_DIM]),
        ("betas", Some(betas), vec![batch, NUM_BETAS]),
        ("d_vertices", d_vertices, vec![batch, NUM_VERTS, 3]),
        ("d_joints", d_joints, vec![batch, NUM_JOINTS, 3]),
    ];
    for (name, t, want) in &checks {
        let Some(t) = t else { continue };
        t.expect_dtype(&label, name, DType::F32)?;
        if t.shape() != want.as_slice() {
            return Err(shape_err(
                &label,
                format!(
                    "{name} {:?} must be {want:?} (B = {batch} from pose)",
                    t.shape()
                ),
            ));
        }
    }
    let ctx = pose.ctx();
    // The per-vertex stages keep two vec4s per vertex.
    let vertex_bytes = (batch * NUM_VERTS * 16) as u64;
    let max_binding = ctx.limits.max_storage_buffer_binding_size;
    if d_vertices.is_some() && vertex_bytes > max_binding {
        return Err(shape_err(
            &label,
            format!(
                "the backward keeps [{batch}, {NUM_VERTS}] vec4s ({vertex_bytes} bytes), over this \
                 adapter's storage binding limit of {max_binding} bytes: split the batch"
            ),
        ));
    }
    let grads = LbsGrads {
        pose: Tensor::empty(ctx, &[batch, POSE_DIM], DType::F32),
        betas: Tensor::empty(ctx, &[batch, NUM_BETAS], DType::F32),
        trans: Tensor::empty(ctx, &[batch, 3], DType::F32),
    };
    let chain_groups = grid_1d((batch as u32).div_ceil(64));
    let dummy = Tensor::zeros(ctx, &[4]);
    let reduced = match d_vertices {
        Some(dv) => vertex_stages(model, pose, betas, dv, kernel, saved, &label)?,
        None => dummy.clone(),
    };
    ctx.launch(&CHAIN_BACKWARD)
        .label(&label)
        .params(&chain_params(
            batch,
            &model.model,
            d_vertices.is_some(),
            d_joints.is_some(),
        ))
        .bind(&[
            pose.buffer(),
            betas.buffer(),
            model.model.jblend.buffer(),
            reduced.buffer(),
            d_joints.unwrap_or(&dummy).buffer(),
            grads.pose.buffer(),
            grads.betas.buffer(),
            grads.trans.buffer(),
        ])
        .grid(chain_groups)?;
    Ok(grads)
}

/// The first three stages: A and the pose features, the per-vertex
/// gradients, and their per-batch sums ([B, 86] vec4).
fn vertex_stages(
    model: &ManoGradModel,
    pose: &Tensor,
    betas: &Tensor,
    d_vertices: &Tensor,
    kernel: SkinKernel,
    saved: Option<&LbsSaved>,
    label: &str,
) -> Result<Tensor> {
    let ctx = pose.ctx();
    let batch = pose.shape()[0];
    let (a, feat) = match saved {
        Some(s) => (s.a.clone(), s.feat.clone()),
        None => {
            let a = Tensor::empty(ctx, &[batch, NUM_JOINTS, 3, 4], DType::F32);
            let feat = Tensor::empty(ctx, &[batch, PADDED_FEATURES], DType::F32);
            ctx.launch(&CHAIN_FORWARD)
                .label(label)
                .params(&chain_params(batch, &model.model, true, false))
                .bind(&[
                    pose.buffer(),
                    betas.buffer(),
                    model.model.jblend.buffer(),
                    a.buffer(),
                    feat.buffer(),
                ])
                .grid(grid_1d((batch as u32).div_ceil(64)))?;
            (a, feat)
        }
    };
    let n = (batch * NUM_VERTS) as u32;
    let m = &model.model;
    let h = Tensor::empty(ctx, &[batch, NUM_VERTS, 4], DType::F32);
    let reduced = Tensor::empty(ctx, &[batch, REDUCED_VEC4S, 4], DType::F32);
    match kernel {
        SkinKernel::PerVertex => {
            let d_posed = Tensor::empty(ctx, &[batch, NUM_VERTS, 4], DType::F32);
            vertex_stage(
                ctx,
                &VERTEX_GRADS,
                label,
                n,
                &[
                    m.shape_blend.buffer(),
                    m.posedirs.buffer(),
                    m.weights.buffer(),
                    betas.buffer(),
                    feat.buffer(),
                    a.buffer(),
                    d_vertices.buffer(),
                    h.buffer(),
                    d_posed.buffer(),
                ],
                n.div_ceil(256),
            )?;
            // `reduce` takes the invocation count.
            let tasks = (batch * REDUCE_TASKS) as u32;
            vertex_stage(
                ctx,
                &REDUCE,
                label,
                tasks,
                &[
                    m.shape_blend.buffer(),
                    m.posedirs.buffer(),
                    m.weights.buffer(),
                    d_vertices.buffer(),
                    h.buffer(),
                    d_posed.buffer(),
                    reduced.buffer(),
                ],
                tasks.div_ceil(64),
            )?;
        }
        SkinKernel::Blocked => {
            // v3: both projections onto the posedirs are matmuls (the
            // forward's blend where it was kept).
            let blend = match saved.and_then(|s| s.blend.clone()) {
                Some(blend) => blend,
                None => pose_blend(m, &feat)?,
            };
            // d v_posed in the blend's layout: [B, BLEND_WIDTH].
            let d_posed = Tensor::zeros(ctx, &[batch, BLEND_WIDTH]);
            vertex_stage(
                ctx,
                &VERTEX_GRADS_BLOCKED,
                label,
                n,
                &[
                    m.shape_blend.buffer(),
                    blend.buffer(),
                    m.weights.buffer(),
                    betas.buffer(),
                    d_vertices.buffer(),
                    a.buffer(),
                    h.buffer(),
                    d_posed.buffer(),
                ],
                blocks_of(batch).div_ceil(64),
            )?;
            let d_features = mm(&d_posed, &m.posedirs_t)?;
            // `reduce_blocked` takes the batch.
            let tasks = batch.div_ceil(4) as u32 * REDUCE_BLOCKED_TASKS as u32;
            vertex_stage(
                ctx,
                &REDUCE_BLOCKED,
                label,
                batch as u32,
                &[
                    m.shape_blend.buffer(),
                    d_features.buffer(),
                    m.weights.buffer(),
                    d_vertices.buffer(),
                    h.buffer(),
                    d_posed.buffer(),
                    reduced.buffer(),
                ],
                tasks.div_ceil(64),
            )?;
        }
    }
    Ok(reduced)
}

/// Backward of `ops::lbs::keypoints21`: (d vertices [B, V, 3], d joints
/// [B, 16, 3]) from d keypoints [B, 21, 3].
pub fn keypoints21_backward(
    d_keypoints: &Tensor,
    num_verts: usize,
    fingertips: &[u32; 5],
) -> Result<(Tensor, Tensor)> {
    let label = format!(
        "keypoints21 backward d_keypoints {:?} num_verts {num_verts} fingertips {fingertips:?}",
        d_keypoints.shape()
    );
    d_keypoints.expect_dtype(&label, "d_keypoints", DType::F32)?;
    let s = d_keypoints.shape();
    if s.len() != 3 || s[1] != 21 || s[2] != 3 {
        return Err(shape_err(&label, "d_keypoints must be [B, 21, 3]"));
    }
    if let Some(&bad) = fingertips.iter().find(|&&v| v as usize >= num_verts) {
        return Err(shape_err(
            &label,
            format!("fingertip vertex {bad} is out of range for {num_verts} vertices"),
        ));
    }
    let batch = s[0];
    let ctx = d_keypoints.ctx();
    let d_vertices = Tensor::empty(ctx, &[batch, num_verts, 3], DType::F32);
    let d_joints = Tensor::empty(ctx, &[batch, NUM_JOINTS, 3], DType::F32);
    let n = (batch * (num_verts + NUM_JOINTS)) as u32;
    let params = KeypointParams {
        n,
        num_verts: num_verts as u32,
        source: keypoint_sources(fingertips),
        ..Default::default()
    };
    ctx.launch(&KEYPOINTS21_BACKWARD)
        .label(&label)
        .params(&params)
        .bind(&[d_keypoints.buffer(), d_vertices.buffer(), d_joints.buffer()])
        .grid(grid_1d(n.div_ceil(64)))?;
    Ok((d_vertices, d_joints))
}

/// MANO skinning on the tape: (vertices [B, 778, 3], joints [B, 16, 3]) for
/// pose [B, 48], betas [B, 10], trans [B, 3], as `ops::lbs::lbs`.
pub fn mano_lbs(model: &ManoGradModel, pose: &Var, betas: &Var, trans: &Var) -> Result<(Var, Var)> {
    let out = lbs(&model.model, &pose.value, &betas.value, &trans.value)?;
    let inputs = [pose, betas, trans];
    let kernel = SkinKernel::for_adapter(pose.value.ctx());
    let node = |name: &'static str, value: Tensor, of_vertices: bool| {
        let (m, p, b) = (model.clone(), pose.value.clone(), betas.value.clone());
        let saved = out.saved.clone();
        pose.tape().record(
            name,
            &inputs,
            value,
            Box::new(move |g| {
                let (dv, dj) = if of_vertices {
                    (Some(g), None)
                } else {
                    (None, Some(g))
                };
                let grads = lbs_backward_saved(&m, &p, &b, dv, dj, kernel, Some(&saved))?;
                Ok(vec![Some(grads.pose), Some(grads.betas), Some(grads.trans)])
            }),
        )
    };
    let vertices = node("lbs_vertices", out.vertices, true);
    let joints = node("lbs_joints", out.joints, false);
    Ok((vertices, joints))
}

/// The 21 OpenPose keypoints [B, 21, 3] of `vertices` [B, V, 3] and `joints`
/// [B, 16, 3], as `ops::lbs::keypoints21`.
pub fn keypoints21(vertices: &Var, joints: &Var, fingertips: &[u32; 5]) -> Result<Var> {
    let out = keypoints21_forward(&vertices.value, &joints.value, fingertips)?;
    let (nv, tips) = (vertices.shape()[1], *fingertips);
    Ok(vertices.tape().record(
        "keypoints21",
        &[vertices, joints],
        out,
        Box::new(move |g| {
            let (dv, dj) = keypoints21_backward(g, nv, &tips)?;
            Ok(vec![Some(dv), Some(dj)])
        }),
    ))
}
