//! An offscreen wgpu rasteriser for meshes seen by a pinhole camera
//! (`kernels/render_mesh.wgsl`): mesh-id buffer (masks), camera-frame depth,
//! shaded RGB, and per-vertex visibility from the read-back depth.
//!
//! One sample per pixel (no anti-aliasing): a pixel belongs to a triangle
//! when its centre does, so masks are exact point samples. Colours go to an
//! Rgba8Unorm target as given (no sRGB conversion).
//!
//! Each render is its own submit. Compute ops of the runtime record into a
//! deferred encoder, so `render` first calls `ctx.sync()`: whatever the
//! caller computed before is finished before the render runs.

use std::sync::{Arc, Mutex};

use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use wgpu::util::DeviceExt;

use super::camera::Camera;
use super::mesh::{Mesh, DEFAULT_COLOR};
use super::png_io::Image;
use crate::runtime::{shape_err, Context, Error, Kernel, KernelInfo, Result, Source};

const SOURCE: Source = crate::kernel_source!("render_mesh.wgsl");

/// The render pipeline's entry points: not compute kernels, but the layout
/// test ties their uniform to `ViewUniform` all the same.
const VS_MAIN: Kernel<ViewUniform> = Kernel::new(SOURCE, "vs_main");
const FS_SHADED: Kernel<ViewUniform> = Kernel::new(SOURCE, "fs_shaded");
const FS_LABELS: Kernel = Kernel::new(SOURCE, "fs_labels");

/// This file's entry points, for the layout test.
pub(crate) const KERNELS: &[KernelInfo] = &[VS_MAIN.info(), FS_SHADED.info(), FS_LABELS.info()];

const RGB_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const ZBUFFER_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Every colour target above has 4 bytes per pixel.
const TEXEL_BYTES: u32 = 4;

/// How a render is shaded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Produce the shaded RGB image (otherwise only ids and depth).
    pub shaded: bool,
    /// Linear RGB of background pixels.
    pub background: [f32; 3],
    /// colour · (ambient + diffuse · |n · l|), l towards the camera centre.
    pub ambient: f32,
    pub diffuse: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            shaded: true,
            background: [1.0, 1.0, 1.0],
            ambient: 0.3,
            diffuse: 0.7,
        }
    }
}

impl RenderOptions {
    /// Ids and depth only: masks and visibility.
    pub fn labels() -> RenderOptions {
        RenderOptions {
            shaded: false,
            ..RenderOptions::default()
        }
    }
}

/// What one render produced; images are row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Per pixel, 1 + the index of the nearest mesh, or 0 for background.
    pub ids: Vec<u32>,
    /// Per pixel, the camera-frame z (metres) of the nearest surface, or 0
    /// for background.
    pub depth: Vec<f32>,
    /// Shaded RGB, 3 bytes per pixel, when rendered with `shaded`.
    pub rgb: Option<Vec<u8>>,
}

impl Frame {
    /// The binary mask of mesh `id` (1-based, as in `ids`).
    pub fn mask(&self, id: u32) -> Vec<bool> {
        self.ids.iter().map(|&i| i == id).collect()
    }

    /// The number of pixels where mesh `id` is nearest.
    pub fn mask_area(&self, id: u32) -> usize {
        self.ids.iter().filter(|&&i| i == id).count()
    }

    pub fn id_at(&self, x: u32, y: u32) -> u32 {
        self.ids[(y * self.width + x) as usize]
    }

    pub fn depth_at(&self, x: u32, y: u32) -> f32 {
        self.depth[(y * self.width + x) as usize]
    }

    /// The shaded image, if rendered.
    pub fn rgb_image(&self) -> Option<Image> {
        self.rgb.as_ref().map(|data| Image {
            width: self.width,
            height: self.height,
            channels: 3,
            data: data.clone(),
        })
    }

    /// Mesh `id`'s mask as a grey image (255 inside).
    pub fn mask_image(&self, id: u32) -> Image {
        Image {
            width: self.width,
            height: self.height,
            channels: 1,
            data: self
                .ids
                .iter()
                .map(|&i| if i == id { 255 } else { 0 })
                .collect(),
        }
    }

    /// Which `vertices` (world coordinates) the camera sees: a vertex is
    /// visible when it projects inside the image, lies in the kept depth
    /// range, and no surface at its pixel is nearer than its own depth by
    /// more than `eps` metres (so vertices on the silhouette, whose pixel may
    /// show background or a farther surface, count as visible). `eps` should
    /// cover the depth change of a sloped surface across half a pixel.
    pub fn vertex_visibility(
        &self,
        camera: &Camera,
        vertices: &[[f32; 3]],
        eps: f32,
    ) -> Result<Vec<bool>> {
        if camera.width() != self.width || camera.height() != self.height {
            return Err(shape_err(
                "Frame::vertex_visibility",
                format!(
                    "camera image {}x{} differs from the frame {}x{}",
                    camera.width(),
                    camera.height(),
                    self.width,
                    self.height
                ),
            ));
        }
        Ok(vertices
            .iter()
            .map(|&p| {
                let Some([u, v, z]) = camera.project(Vec3::from(p)) else {
                    return false;
                };
                if z < camera.near || z > camera.far {
                    return false;
                }
                let Some((x, y)) = camera.pixel_of(u, v) else {
                    return false;
                };
                let idx = (y * self.width + x) as usize;
                self.ids[idx] == 0 || z <= self.depth[idx] + eps
            })
            .collect())
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GpuVertex {
    position: [f32; 3],
    normal: [f32; 3],
    color: [f32; 3],
    id: u32,
}

const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 4] = wgpu::vertex_attr_array![
    0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Uint32
];

crate::params! {
    /// The view uniform of `kernels/render_mesh.wgsl`.
    struct ViewUniform = View {
        clip_from_camera: [f32; 16],
        camera_from_world: [f32; 16],
        // x: ambient, y: diffuse weight; z, w unused (16-byte alignment).
        shading: [f32; 4],
    }
}

/// Offscreen targets and their readback buffer for one image size.
struct Targets {
    width: u32,
    height: u32,
    rgb: wgpu::Texture,
    ids: wgpu::Texture,
    depth: wgpu::Texture,
    zbuffer: wgpu::Texture,
    /// rgb, ids, depth one after the other, rows padded to 256 bytes.
    readback: wgpu::Buffer,
}

impl Targets {
    fn new(device: &wgpu::Device, width: u32, height: u32) -> Targets {
        let texture = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let target = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render.readback"),
            size: 3 * Self::plane_bytes(width, height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Targets {
            width,
            height,
            rgb: texture("render.rgb", RGB_FORMAT, target),
            ids: texture("render.ids", ID_FORMAT, target),
            depth: texture("render.depth", DEPTH_FORMAT, target),
            zbuffer: texture(
                "render.zbuffer",
                ZBUFFER_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            readback,
        }
    }

    /// copy_texture_to_buffer needs rows aligned to 256 bytes.
    fn padded_row_bytes(width: u32) -> u32 {
        (width * TEXEL_BYTES).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
    }

    fn plane_bytes(width: u32, height: u32) -> u64 {
        Self::padded_row_bytes(width) as u64 * height as u64
    }
}

/// The render pipelines (shaded and labels-only) and cached targets.
pub struct Rasterizer {
    ctx: Arc<Context>,
    layout: wgpu::BindGroupLayout,
    shaded: wgpu::RenderPipeline,
    labels: wgpu::RenderPipeline,
    /// Reused while the image size stays the same.
    targets: Mutex<Option<Targets>>,
}

impl Rasterizer {
    /// Compiles the pipelines; shader or pipeline errors come back as
    /// `Error::Gpu`.
    pub fn new(ctx: &Arc<Context>) -> Result<Rasterizer> {
        let device = &ctx.device;
        let source = crate::runtime::wgsl::expand(SOURCE.name, SOURCE.text)?;
        let scope = crate::runtime::scope::ErrorScope::push(device, wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render_mesh"),
            source: wgpu::ShaderSource::Wgsl(source),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render.view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let target = |format| {
            Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })
        };
        let pipeline = |label, entry, targets: &[Option<wgpu::ColorTargetState>]| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(VS_MAIN.entry),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<GpuVertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &VERTEX_ATTRIBUTES,
                    })],
                },
                // No culling: masks must not depend on the winding of
                // user meshes; the depth test resolves back faces.
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: ZBUFFER_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let shaded = pipeline(
            "render.shaded",
            FS_SHADED.entry,
            &[target(RGB_FORMAT), target(ID_FORMAT), target(DEPTH_FORMAT)],
        );
        let labels = pipeline(
            "render.labels",
            FS_LABELS.entry,
            &[target(ID_FORMAT), target(DEPTH_FORMAT)],
        );
        if let Some(e) = scope.pop() {
            return Err(Error::Gpu {
                op: "compiling the render_mesh pipelines".into(),
                msg: e.to_string(),
            });
        }
        Ok(Rasterizer {
            ctx: ctx.clone(),
            layout,
            shaded,
            labels,
            targets: Mutex::new(None),
        })
    }

    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// Renders `meshes` (mesh k gets id k + 1) as seen by `camera`.
    pub fn render(
        &self,
        camera: &Camera,
        meshes: &[&Mesh],
        options: &RenderOptions,
    ) -> Result<Frame> {
        let (width, height) = (camera.width(), camera.height());
        let label = format!("render of {} meshes at {width}x{height}", meshes.len());
        let max_dim = self.ctx.limits.max_texture_dimension_2d;
        if width > max_dim || height > max_dim {
            return Err(shape_err(
                &label,
                format!("image exceeds the adapter's {max_dim} pixels per side"),
            ));
        }
        let (vertices, indices) = gpu_geometry(meshes, &label)?;
        self.ctx.sync()?;

        let device = &self.ctx.device;
        let scope = crate::runtime::scope::ErrorScope::push(device, wgpu::ErrorFilter::Validation);
        let oom = crate::runtime::scope::ErrorScope::push(device, wgpu::ErrorFilter::OutOfMemory);
        let mut cached = self.targets.lock().unwrap();
        if !matches!(&*cached, Some(t) if t.width == width && t.height == height) {
            *cached = Some(Targets::new(device, width, height));
        }
        let targets = cached.as_ref().unwrap();
        let view = ViewUniform {
            clip_from_camera: camera.clip_from_camera().to_cols_array(),
            camera_from_world: camera.world_to_camera.to_cols_array(),
            shading: [options.ambient, options.diffuse, 0.0, 0.0],
        };
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("render.view"),
            contents: bytemuck::bytes_of(&view),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render.view"),
            layout: &self.layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        let geometry = (!indices.is_empty()).then(|| {
            let vb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("render.vertices"),
                contents: bytemuck::cast_slice(&vertices),
                usage: wgpu::BufferUsages::VERTEX,
            });
            let ib = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("render.indices"),
                contents: bytemuck::cast_slice(&indices),
                usage: wgpu::BufferUsages::INDEX,
            });
            (vb, ib)
        });

        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("render"),
        });
        {
            let views = [&targets.rgb, &targets.ids, &targets.depth]
                .map(|t| t.create_view(&wgpu::TextureViewDescriptor::default()));
            let zview = targets
                .zbuffer
                .create_view(&wgpu::TextureViewDescriptor::default());
            let [r, g, b] = options.background.map(|c| c as f64);
            let attachment = |view, clear| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(clear),
                        store: wgpu::StoreOp::Store,
                    },
                })
            };
            let rgb = attachment(&views[0], wgpu::Color { r, g, b, a: 1.0 });
            let ids = attachment(&views[1], wgpu::Color::TRANSPARENT);
            let depth = attachment(&views[2], wgpu::Color::TRANSPARENT);
            let colour_attachments = if options.shaded {
                vec![rgb, ids, depth]
            } else {
                vec![ids, depth]
            };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("render"),
                color_attachments: &colour_attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &zview,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let Some((vb, ib)) = &geometry {
                pass.set_pipeline(if options.shaded {
                    &self.shaded
                } else {
                    &self.labels
                });
                pass.set_bind_group(0, &bind_group, &[]);
                pass.set_vertex_buffer(0, vb.slice(..));
                pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..indices.len() as u32, 0, 0..1);
            }
        }
        let plane = Targets::plane_bytes(width, height);
        let row = Targets::padded_row_bytes(width);
        let planes = [
            (&targets.rgb, 0u64, options.shaded),
            (&targets.ids, plane, true),
            (&targets.depth, 2 * plane, true),
        ];
        for &(texture, offset, wanted) in &planes {
            if wanted {
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: &targets.readback,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset,
                            bytes_per_row: Some(row),
                            rows_per_image: Some(height),
                        },
                    },
                    wgpu::Extent3d {
                        width,
                        height,
                        depth_or_array_layers: 1,
                    },
                );
            }
        }
        self.ctx.queue.submit([encoder.finish()]);
        let oom_err = oom.pop();
        let val_err = scope.pop();
        if let Some(e) = oom_err {
            return Err(Error::OutOfMemory {
                op: label,
                msg: e.to_string(),
            });
        }
        if let Some(e) = val_err {
            return Err(Error::Gpu {
                op: label,
                msg: e.to_string(),
            });
        }

        let (tx, rx) = std::sync::mpsc::channel();
        let first = if options.shaded { 0 } else { plane };
        let slice = targets.readback.slice(first..3 * plane);
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu {
                op: label.clone(),
                msg: e.to_string(),
            })?;
        rx.recv()
            .map_err(|e| Error::Readback(e.to_string()))?
            .map_err(|e| Error::Readback(e.to_string()))?;
        let mapped = slice
            .get_mapped_range()
            .map_err(|e| Error::Readback(e.to_string()))?;
        // Offsets below are relative to the mapped start.
        let plane_at = |offset: u64| &mapped[(offset - first) as usize..][..plane as usize];
        let unpad = |bytes: &[u8], texel_row: usize| -> Vec<u8> {
            let mut out = Vec::with_capacity(texel_row * height as usize);
            for r in bytes.chunks(row as usize).take(height as usize) {
                out.extend_from_slice(&r[..texel_row]);
            }
            out
        };
        let texel_row = (width * TEXEL_BYTES) as usize;
        let ids: Vec<u32> = bytemuck::pod_collect_to_vec(&unpad(plane_at(plane), texel_row));
        let depth: Vec<f32> = bytemuck::pod_collect_to_vec(&unpad(plane_at(2 * plane), texel_row));
        let rgb = options.shaded.then(|| {
            let rgba = unpad(plane_at(0), texel_row);
            rgba.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect()
        });
        drop(mapped);
        targets.readback.unmap();
        Ok(Frame {
            width,
            height,
            ids,
            depth,
            rgb,
        })
    }
}

/// One vertex buffer and one index buffer for all meshes, with area-weighted
/// normals, colours and mesh ids baked into the vertices.
fn gpu_geometry(meshes: &[&Mesh], label: &str) -> Result<(Vec<GpuVertex>, Vec<u32>)> {
    let total_vertices: usize = meshes.iter().map(|m| m.positions.len()).sum();
    if total_vertices > u32::MAX as usize / 2 {
        return Err(shape_err(
            label,
            format!("{total_vertices} vertices in all: too many for 32-bit indices"),
        ));
    }
    let mut vertices = Vec::with_capacity(total_vertices);
    let mut indices = Vec::with_capacity(meshes.iter().map(|m| m.faces.len() * 3).sum());
    for (k, mesh) in meshes.iter().enumerate() {
        let n = mesh.positions.len();
        if let Some(colors) = &mesh.colors {
            if colors.len() != n {
                return Err(shape_err(
                    label,
                    format!("mesh {k}: {} colours for {n} vertices", colors.len()),
                ));
            }
        }
        if let Some(f) = mesh
            .faces
            .iter()
            .position(|f| f.iter().any(|&i| i as usize >= n))
        {
            return Err(shape_err(
                label,
                format!(
                    "mesh {k}: face {f} = {:?} indexes past its {n} vertices",
                    mesh.faces[f]
                ),
            ));
        }
        let base = vertices.len() as u32;
        let normals = mesh.vertex_normals();
        for (i, (&position, &normal)) in mesh.positions.iter().zip(&normals).enumerate() {
            vertices.push(GpuVertex {
                position,
                normal,
                color: mesh.colors.as_ref().map_or(DEFAULT_COLOR, |c| c[i]),
                id: k as u32 + 1,
            });
        }
        indices.extend(mesh.faces.iter().flatten().map(|&i| base + i));
    }
    Ok((vertices, indices))
}
