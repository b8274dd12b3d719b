// The MANO kinematic chain shared by the skinning kernels: lbs's `chain`
// and lbs_backward's `chain_forward` / `chain_backward` run the same code,
// so the backward recomputes exactly the forward's transforms.
//
// The including kernel declares the struct `ChainParams` (with `batch` and
// `parents`, the parent of each joint, joint 0's entry unused) and binds
// c_jblend ([1 + NB][NJ] vec4: J_template then J_shapedirs per beta), and,
// where it calls store_transforms, chain_a ([B][NJ][3] rows of A) and
// chain_feat ([B][136] pose features). The uniform and the pose and betas
// inputs sit in slots 0-2 in every chain stage, so they are bound here.

//! include common/mano.wgsl
//! include common/rotation.wgsl

@group(0) @binding(0) var<uniform> cp: ChainParams;
@group(0) @binding(1) var<storage, read> c_pose: array<f32>;
@group(0) @binding(2) var<storage, read> c_betas: array<f32>;

// The chain of the current batch item, filled by `run_chain`.
var<private> rest: array<vec3<f32>, 16>;
var<private> rot: array<mat3x3<f32>, 16>;
// Global transforms G_j = [gm_j | gt_j].
var<private> gm: array<mat3x3<f32>, 16>;
var<private> gt: array<vec3<f32>, 16>;

fn parent_of(j: u32) -> u32 {
    return cp.parents[j / 4u][j % 4u];
}

fn axis_angle(b: u32, j: u32) -> vec3<f32> {
    let o = b * 3u * NJ + 3u * j;
    return vec3<f32>(c_pose[o], c_pose[o + 1u], c_pose[o + 2u]);
}

// Rest joints J = J_template + J_shapedirs·β, rotations and global transforms.
fn run_chain(b: u32) {
    for (var j = 0u; j < NJ; j++) {
        rest[j] = c_jblend[j].xyz;
    }
    for (var l = 0u; l < NB; l++) {
        let beta = c_betas[b * NB + l];
        for (var j = 0u; j < NJ; j++) {
            rest[j] += c_jblend[(1u + l) * NJ + j].xyz * beta;
        }
    }
    for (var j = 0u; j < NJ; j++) {
        let r = rodrigues(axis_angle(b, j));
        rot[j] = r;
        if j == 0u {
            gm[0] = r;
            gt[0] = rest[0];
        } else {
            let p = parent_of(j);
            gm[j] = gm[p] * r;
            gt[j] = gm[p] * (rest[j] - rest[p]) + gt[p];
        }
    }
}

// Writes A_j = G_j − [0 | G_j·J_j] as 3 row vec4s and the 135 pose features
// (R_j − I of joints 1..15, row-major, padded to 136) of batch item b, from
// the transforms `run_chain` left.
fn store_transforms(b: u32) {
    for (var j = 0u; j < NJ; j++) {
        // Rows of M are the columns of Mᵀ; A's last column is t − M J.
        let mt = transpose(gm[j]);
        let at = gt[j] - gm[j] * rest[j];
        let o = (b * NJ + j) * 3u;
        chain_a[o] = vec4<f32>(mt[0], at.x);
        chain_a[o + 1u] = vec4<f32>(mt[1], at.y);
        chain_a[o + 2u] = vec4<f32>(mt[2], at.z);
        if j > 0u {
            // Row-major (R − I): row i is column i of (R − I)ᵀ.
            let ft = transpose(rot[j]);
            let fb = b * 4u * NF4 + (j - 1u) * 9u;
            for (var i = 0u; i < 3u; i++) {
                var row = ft[i];
                row[i] -= 1.0;
                chain_feat[fb + 3u * i] = row.x;
                chain_feat[fb + 3u * i + 1u] = row.y;
                chain_feat[fb + 3u * i + 2u] = row.z;
            }
        }
    }
    chain_feat[b * 4u * NF4 + 135u] = 0.0;
}

// The chain of batch item b with A and the pose features stored; false for
// an invocation past the batch.
fn chain_and_store(b: u32) -> bool {
    if b >= cp.batch {
        return false;
    }
    run_chain(b);
    store_transforms(b);
    return true;
}
