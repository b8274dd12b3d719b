// Backward of conv3d, part 1 of 3: the ReLU mask (the math of the backward:
// common/conv3d_backward_params.wgsl).
//
// the ReLU mask (conv3d_backward_dx.wgsl and conv3d_backward_dw.wgsl
// take the masked g).
// - relu_mask / relu_mask_vec4: g = dy where the saved output y > 0, else 0.

//! include common/index.wgsl

// Workgroup size of the flat 1-D entry points (flat_id reads it).
override WG: u32 = 64u;

//! include common/conv3d_backward_params.wgsl

@group(0) @binding(0) var<uniform> p: Params;

// relu_mask
@group(0) @binding(1) var<storage, read> mask_y: array<f32>;
@group(0) @binding(2) var<storage, read> mask_dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> mask_out: array<f32>;
// relu_mask_vec4
@group(0) @binding(1) var<storage, read> mask_y4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> mask_dy4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> mask_out4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn relu_mask(ids: FlatIds) {
    let i = flat_id(ids);
    if i < p.count {
        mask_out[i] = select(0.0, mask_dy[i], mask_y[i] > 0.0);
    }
}

@compute @workgroup_size(WG)
fn relu_mask_vec4(ids: FlatIds) {
    let i = flat_id(ids);
    if i < p.count {
        mask_out4[i] = select(vec4<f32>(0.0), mask_dy4[i], mask_y4[i] > vec4<f32>(0.0));
    }
}
