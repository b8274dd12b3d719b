// Triangle-mesh rasteriser (src/render/rasterizer.rs): one vertex stage and
// two fragment stages over a Depth32Float depth test.
//
// vs_main     world position -> camera frame -> clip space (OpenCV pinhole,
//             the projection matrix is built on the host: src/render/camera.rs).
// fs_shaded   three targets: shaded RGB (Lambert + ambient, headlight at the
//             camera centre, two-sided so winding errors do not go black),
//             the mesh id (R32Uint, 0 = background) and the camera-frame depth
//             z in metres (R32Float, 0 = background).
// fs_labels   only the id and depth targets: masks and visibility, no shading.

struct View {
    clip_from_camera: mat4x4<f32>,
    camera_from_world: mat4x4<f32>,
    // x: ambient, y: diffuse weight; z, w unused (16-byte alignment).
    shading: vec4<f32>,
}

@group(0) @binding(0) var<uniform> view: View;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) id: u32,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) p_cam: vec3<f32>,
    @location(1) n_cam: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) @interpolate(flat) id: u32,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut = VertexOut();
    let p_cam = view.camera_from_world * vec4<f32>(v.position, 1.0);
    out.clip = view.clip_from_camera * p_cam;
    out.p_cam = p_cam.xyz;
    // The extrinsics are rigid, so the rotation part maps normals too.
    out.n_cam = (view.camera_from_world * vec4<f32>(v.normal, 0.0)).xyz;
    out.color = v.color;
    out.id = v.id;
    return out;
}

struct ShadedOut {
    @location(0) rgb: vec4<f32>,
    @location(1) id: u32,
    @location(2) depth: f32,
}

@fragment
fn fs_shaded(in: VertexOut) -> ShadedOut {
    // The face normal from screen-space derivatives stands in where the
    // vertex normal is degenerate (a vertex in no proper face).
    let face_n = cross(dpdx(in.p_cam), dpdy(in.p_cam));
    let vertex_n = in.n_cam;
    let use_vertex = dot(vertex_n, vertex_n) > 1e-12;
    let raw_n = select(face_n, vertex_n, use_vertex);
    let n = raw_n * inverseSqrt(max(dot(raw_n, raw_n), 1e-30));
    let to_light = normalize(-in.p_cam);
    let lambert = abs(dot(n, to_light));
    let shade = view.shading.x + view.shading.y * lambert;
    var out: ShadedOut = ShadedOut();
    out.rgb = vec4<f32>(clamp(in.color * shade, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    out.id = in.id;
    out.depth = in.p_cam.z;
    return out;
}

struct LabelOut {
    @location(0) id: u32,
    @location(1) depth: f32,
}

@fragment
fn fs_labels(in: VertexOut) -> LabelOut {
    var out: LabelOut = LabelOut();
    out.id = in.id;
    out.depth = in.p_cam.z;
    return out;
}
