// Evaluation metrics (SPEC §6): contact confusion counts and the per-clip
// sums behind MPJPE / PA-MPJPE. The 3×3 SVD of PA-MPJPE runs on the host
// (src/metrics/svd3.rs) between `clip_moments` and `joint_errors`.
//
// v1 `contact_counts`: true positives, false positives and false negatives
//   of `pred > threshold` (threshold 0 for logits = sigmoid > 0.5) over n
//   entries. Grid-stride over vec4s of predictions (llvmpipe scalarises every
//   per-lane load; vec4s quarter their count); each invocation counts in
//   vec4<u32> registers, then a workgroup adds its invocations' counts with
//   workgroup atomics and one invocation adds the workgroup's total to the
//   global counters: one global atomic per workgroup and counter, and only
//   two barriers per workgroup (the launcher keeps the grid small, so there
//   are few workgroups on lavapipe). Labels are either f32 0/1 (> 0.5 is a
//   contact) or, with GT_PACKED, u8 bytes packed four to a little-endian u32
//   (the dataset's storage, a quarter of the memory). The packed loop takes
//   one vec4 of label words (16 labels) per step, so every load is a whole
//   vec4 with a static lane index (indexing a vector in memory by i % 4 was
//   scalarised by llvmpipe: 53 -> 28 ms at 512 x 30 x 778 on 2 cores). The
//   tail past n is masked out.
// v1 `clip_moments`: one invocation per clip: centroids of predicted and
//   ground-truth joints over all frames × joints, then, in a second pass over
//   the centred points (no cancellation from raw moments), the
//   cross-covariance E[gt' pred'ᵀ] and the prediction's variance E|pred'|².
// v1 `joint_errors`: one invocation per (clip, frame): the sum over joints of
//   |pred − gt| and of |s R pred + t − gt| with the clip's similarity
//   transform (three rows [sR | t] per clip, from the host).

// ---- contact counts ---------------------------------------------------------

struct ContactParams {
    n: u32,
    n_vec4: u32,
    // ceil(n / 16): steps of the packed loop.
    n_vec16: u32,
    threshold: f32,
}

override WG: u32 = 256u;
override GT_PACKED: bool = false;

@group(0) @binding(0) var<uniform> cpar: ContactParams;
@group(0) @binding(1) var<storage, read> c_pred: array<vec4<f32>>;
// f32 bits (GT_PACKED false) or four packed bytes per u32 (GT_PACKED true).
@group(0) @binding(2) var<storage, read> c_gt: array<vec4<u32>>;
// [true positives, false positives, false negatives, unused]
@group(0) @binding(3) var<storage, read_write> c_counts: array<atomic<u32>>;

var<workgroup> wg_counts: array<atomic<u32>, 3>;

@compute @workgroup_size(WG)
fn contact_counts(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    if lid.x == 0u {
        atomicStore(&wg_counts[0], 0u);
        atomicStore(&wg_counts[1], 0u);
        atomicStore(&wg_counts[2], 0u);
    }
    workgroupBarrier();
    let stride = nwg.x * nwg.y * WG;
    let lanes = vec4<u32>(0u, 1u, 2u, 3u);
    let zero = vec4<u32>(0u);
    let one = vec4<u32>(1u);
    let threshold = vec4<f32>(cpar.threshold);
    var tp = zero;
    var fp = zero;
    var fn_ = zero;
    let first = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if GT_PACKED {
        // One vec4 of label words (16 labels) and four vec4s of predictions
        // per step.
        let shifts = vec4<u32>(0u, 8u, 16u, 24u);
        for (var q = first; q < cpar.n_vec16; q += stride) {
            let words = c_gt[q];
            for (var k = 0u; k < 4u; k++) {
                let v = 4u * q + k;
                let valid = select(zero, one, vec4<u32>(4u * v) + lanes < vec4<u32>(cpar.n));
                // Clamped: the last step may run past the predictions (masked).
                let pred = select(zero, valid, c_pred[min(v, cpar.n_vec4 - 1u)] > threshold);
                let bytes = (vec4<u32>(words[k]) >> shifts) & vec4<u32>(0xffu);
                let gt = select(zero, valid, bytes != zero);
                let both = pred & gt;
                tp += both;
                fp += pred - both;
                fn_ += gt - both;
            }
        }
    } else {
        for (var v = first; v < cpar.n_vec4; v += stride) {
            let valid = select(zero, one, vec4<u32>(4u * v) + lanes < vec4<u32>(cpar.n));
            let pred = select(zero, valid, c_pred[v] > threshold);
            let gt = select(zero, valid, bitcast<vec4<f32>>(c_gt[v]) > vec4<f32>(0.5));
            let both = pred & gt;
            tp += both;
            fp += pred - both;
            fn_ += gt - both;
        }
    }
    atomicAdd(&wg_counts[0], tp.x + tp.y + tp.z + tp.w);
    atomicAdd(&wg_counts[1], fp.x + fp.y + fp.z + fp.w);
    atomicAdd(&wg_counts[2], fn_.x + fn_.y + fn_.z + fn_.w);
    workgroupBarrier();
    if lid.x == 0u {
        atomicAdd(&c_counts[0], atomicLoad(&wg_counts[0]));
        atomicAdd(&c_counts[1], atomicLoad(&wg_counts[1]));
        atomicAdd(&c_counts[2], atomicLoad(&wg_counts[2]));
    }
}

// ---- joint errors -------------------------------------------------------------

struct PoseParams {
    clips: u32,
    frames: u32,
    joints: u32,
    _pad: u32,
}

const POSE_WG: u32 = 64u;

@group(0) @binding(0) var<uniform> ppar: PoseParams;
// [clips, frames, joints, 3], metres.
@group(0) @binding(1) var<storage, read> m_pred: array<f32>;
@group(0) @binding(2) var<storage, read> m_gt: array<f32>;
// clip_moments: [clips][5]: (mean pred, E|pred'|²), (mean gt, 0), then the
// rows a of E[gt'_a pred'ᵀ] as (xyz, 0).
@group(0) @binding(3) var<storage, read_write> m_moments: array<vec4<f32>>;
// joint_errors: [clips][3] rows of [sR | t].
@group(0) @binding(3) var<storage, read> m_transforms: array<vec4<f32>>;
// joint_errors: [clips * frames] (Σ|pred − gt|, Σ|aligned pred − gt|).
@group(0) @binding(4) var<storage, read_write> m_errors: array<vec2<f32>>;

fn pred_at(i: u32) -> vec3<f32> {
    return vec3<f32>(m_pred[3u * i], m_pred[3u * i + 1u], m_pred[3u * i + 2u]);
}

fn gt_at(i: u32) -> vec3<f32> {
    return vec3<f32>(m_gt[3u * i], m_gt[3u * i + 1u], m_gt[3u * i + 2u]);
}

@compute @workgroup_size(POSE_WG)
fn clip_moments(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = (wid.x + wid.y * nwg.x) * POSE_WG + lid.x;
    if c >= ppar.clips {
        return;
    }
    let n = ppar.frames * ppar.joints;
    let first = c * n;
    var mean_p = vec3<f32>(0.0);
    var mean_g = vec3<f32>(0.0);
    for (var k = 0u; k < n; k++) {
        mean_p += pred_at(first + k);
        mean_g += gt_at(first + k);
    }
    let inv_n = 1.0 / f32(n);
    mean_p *= inv_n;
    mean_g *= inv_n;
    var row0 = vec3<f32>(0.0);
    var row1 = vec3<f32>(0.0);
    var row2 = vec3<f32>(0.0);
    var var_p = 0.0;
    for (var k = 0u; k < n; k++) {
        let p = pred_at(first + k) - mean_p;
        let g = gt_at(first + k) - mean_g;
        row0 += g.x * p;
        row1 += g.y * p;
        row2 += g.z * p;
        var_p += dot(p, p);
    }
    let o = 5u * c;
    m_moments[o] = vec4<f32>(mean_p, var_p * inv_n);
    m_moments[o + 1u] = vec4<f32>(mean_g, 0.0);
    m_moments[o + 2u] = vec4<f32>(row0 * inv_n, 0.0);
    m_moments[o + 3u] = vec4<f32>(row1 * inv_n, 0.0);
    m_moments[o + 4u] = vec4<f32>(row2 * inv_n, 0.0);
}

@compute @workgroup_size(POSE_WG)
fn joint_errors(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let cf = (wid.x + wid.y * nwg.x) * POSE_WG + lid.x;
    if cf >= ppar.clips * ppar.frames {
        return;
    }
    let c = cf / ppar.frames;
    let r0 = m_transforms[3u * c];
    let r1 = m_transforms[3u * c + 1u];
    let r2 = m_transforms[3u * c + 2u];
    var plain = 0.0;
    var aligned = 0.0;
    for (var j = 0u; j < ppar.joints; j++) {
        let i = cf * ppar.joints + j;
        let p = pred_at(i);
        let g = gt_at(i);
        plain += length(p - g);
        let a = vec3<f32>(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
        aligned += length(a - g);
    }
    m_errors[cf] = vec2<f32>(plain, aligned);
}
