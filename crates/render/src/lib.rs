//! Headless rendering of FLAME-layout meshes on the CPU: smooth-shaded, lit, depth-tested,
//! anti-aliased (supersampled) images from a fixed frontal camera, with no display and no GPU.
//!
//! Rasterisation is the `euc` software renderer behind [`MeshRenderer`]; everything else here
//! (camera, shading, heatmaps, labels, video and glTF output) is independent of it.

// Index loops read more clearly than iterator chains in the pixel code here.
#![allow(clippy::needless_range_loop)]

pub mod colormap;
pub mod glb;
pub mod image;
pub mod panels;
pub mod video;

use euc::Pipeline;
use euc::buffer::Buffer2d;
use euc::rasterizer::{BackfaceCullingDisabled, Triangles};
use vek::{Mat4, Vec3, Vec4};

pub use crate::image::Image;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
    #[error("{path}: {reason}")]
    Io {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error("{0}")]
    Tool(String),
    /// An input array that cannot be read (the error names the file).
    #[error(transparent)]
    Npy(#[from] formats::npy::NpyError),
}

/// A fixed camera looking at `target` from `distance` metres in front (+z), turned by `yaw`
/// radians about the vertical axis (positive yaw shows the head's left side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    pub distance: f32,
    pub yaw: f32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    pub target: [f32; 3],
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            distance: 0.75,
            yaw: 0.0,
            fov_y: 25f32.to_radians(),
            target: [0.0, -0.02, 0.0],
        }
    }
}

impl Camera {
    fn eye(&self) -> Vec3<f32> {
        let t = Vec3::from(self.target);
        t + Vec3::new(self.yaw.sin(), 0.0, self.yaw.cos()) * self.distance
    }

    /// View-projection matrix (right-handed, OpenGL clip space).
    pub fn matrix(&self) -> Mat4<f32> {
        let proj = Mat4::perspective_fov_rh_no(
            self.fov_y,
            self.width as f32,
            self.height as f32,
            0.01,
            10.0,
        );
        let view = Mat4::look_at_rh(self.eye(), Vec3::from(self.target), Vec3::unit_y());
        proj * view
    }

    /// Pixel coordinates (x right, y down) of a point, as the rasteriser maps it.
    pub fn project(&self, p: [f32; 3]) -> [f32; 2] {
        let c = self.matrix() * Vec4::new(p[0], p[1], p[2], 1.0);
        let (x, y) = (c.x / c.w, c.y / c.w);
        [
            (x + 1.0) * self.width as f32 * 0.5,
            (1.0 - y) * self.height as f32 * 0.5,
        ]
    }

    /// Centres the camera on the bounding box of `verts` (x, y, z triples).
    pub fn centred_on(mut self, verts: &[f32]) -> Self {
        let (lo, hi) = bounds(verts);
        if lo[0].is_finite() {
            self.target = [
                (lo[0] + hi[0]) / 2.0,
                (lo[1] + hi[1]) / 2.0,
                (lo[2] + hi[2]) / 2.0,
            ];
        }
        self
    }
}

/// Per-axis minimum and maximum of `(N, 3)` positions (`±∞` for none): the camera's target
/// and glTF's POSITION bounds.
pub(crate) fn bounds(p: &[f32]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for c in p.chunks_exact(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k]);
        }
    }
    (lo, hi)
}

/// Default skin tone.
pub const SKIN: [f32; 3] = [0.80, 0.68, 0.58];

/// Renders triangle meshes with one topology.
#[derive(Debug, Clone)]
pub struct MeshRenderer {
    indices: Vec<u32>,
    n_verts: usize,
    /// Samples per pixel along each axis (2 = 4× supersampling).
    pub supersample: usize,
    pub background: [u8; 3],
    /// Base colour per vertex when a frame gives none (skin, lips, eyes, mouth): see
    /// [`MeshRenderer::set_paint`]; uniform skin without it.
    paint: Option<Vec<[f32; 3]>>,
}

struct Shade<'a> {
    mvp: Mat4<f32>,
    pos: &'a [Vec3<f32>],
    normals: &'a [Vec3<f32>],
    colors: Option<&'a [[f32; 3]]>,
    view_dir: Vec3<f32>,
    light: Vec3<f32>,
    half: Vec3<f32>,
}

impl Pipeline for Shade<'_> {
    type Vertex = u32;
    type VsOut = (Vec3<f32>, Vec3<f32>);
    type Pixel = u32;

    fn vert(&self, v: &u32) -> ([f32; 4], Self::VsOut) {
        let i = *v as usize;
        let c = self.colors.map_or(SKIN, |c| c[i]);
        (
            (self.mvp * Vec4::from_point(self.pos[i])).into_array(),
            (self.normals[i], Vec3::from(c)),
        )
    }

    fn frag(&self, (n, c): &Self::VsOut) -> u32 {
        let mut n = n.normalized();
        if n.dot(self.view_dir) < 0.0 {
            n = -n; // two-sided: inner surfaces (mouth cavity) are lit too
        }
        let diffuse = n.dot(self.light).max(0.0);
        let spec = n.dot(self.half).max(0.0).powf(24.0);
        let l = 0.28 + 0.62 * diffuse;
        let rgb =
            (*c * l + Vec3::broadcast(0.12 * spec)).map(|x| (x.clamp(0.0, 1.0) * 255.0) as u32);
        0xff00_0000 | (rgb.x << 16) | (rgb.y << 8) | rgb.z
    }
}

impl MeshRenderer {
    pub fn new(faces: &[[u32; 3]], n_verts: usize) -> Result<Self, RenderError> {
        if let Some(f) = faces
            .iter()
            .find(|f| f.iter().any(|&i| i as usize >= n_verts))
        {
            return Err(RenderError::Input {
                what: "faces".into(),
                reason: format!("face {f:?} indexes past the {n_verts} vertices"),
            });
        }
        Ok(Self {
            indices: faces.iter().flatten().copied().collect(),
            n_verts,
            supersample: 2,
            background: [255, 255, 255],
            paint: None,
        })
    }

    /// Sets the base colours (one per vertex) used by frames rendered without colours.
    pub fn set_paint(&mut self, paint: Vec<[f32; 3]>) -> Result<(), RenderError> {
        if paint.len() != self.n_verts {
            return Err(RenderError::Input {
                what: "paint".into(),
                reason: format!("{} colours for {} vertices", paint.len(), self.n_verts),
            });
        }
        self.paint = Some(paint);
        Ok(())
    }

    pub fn n_verts(&self) -> usize {
        self.n_verts
    }

    /// Area-weighted vertex normals.
    fn normals(&self, pos: &[Vec3<f32>]) -> Vec<Vec3<f32>> {
        let mut n = vec![Vec3::zero(); pos.len()];
        for f in self.indices.chunks_exact(3) {
            let (a, b, c) = (pos[f[0] as usize], pos[f[1] as usize], pos[f[2] as usize]);
            let fn_ = (b - a).cross(c - a);
            for &i in f {
                n[i as usize] += fn_;
            }
        }
        n
    }

    /// One frame: `verts` is `V × 3` (metres); `colors` optional per-vertex RGB in [0, 1].
    pub fn render(
        &self,
        verts: &[f32],
        colors: Option<&[[f32; 3]]>,
        cam: &Camera,
    ) -> Result<Image, RenderError> {
        if verts.len() != self.n_verts * 3 {
            return Err(RenderError::Input {
                what: "vertices".into(),
                reason: format!("{} values, expected {} × 3", verts.len(), self.n_verts),
            });
        }
        if colors.is_some_and(|c| c.len() != self.n_verts) {
            return Err(RenderError::Input {
                what: "vertex colours".into(),
                reason: format!("expected {} colours", self.n_verts),
            });
        }
        let s = self.supersample.max(1);
        let (w, h) = (cam.width * s, cam.height * s);
        let big = Camera {
            width: w,
            height: h,
            ..*cam
        };
        let pos: Vec<Vec3<f32>> = verts
            .chunks_exact(3)
            .map(|p| Vec3::new(p[0], p[1], p[2]))
            .collect();
        let normals = self.normals(&pos);
        let colors = colors.or(self.paint.as_deref());
        let view_dir = (big.eye() - Vec3::from(cam.target)).normalized();
        let light = (view_dir + Vec3::new(-0.35, 0.45, 0.0)).normalized();
        let half = (light + view_dir).normalized();
        let bg = 0xff00_0000
            | ((self.background[0] as u32) << 16)
            | ((self.background[1] as u32) << 8)
            | self.background[2] as u32;
        let mut color = Buffer2d::new([w, h], bg);
        let mut depth = Buffer2d::new([w, h], 1.0f32);
        Shade {
            mvp: big.matrix(),
            pos: &pos,
            normals: &normals,
            colors,
            view_dir,
            light,
            half,
        }
        .draw::<Triangles<Buffer2d<f32>, BackfaceCullingDisabled>, _>(
            &self.indices,
            &mut color,
            Some(&mut depth),
        );
        // Box-filter the supersampled frame down to the output size.
        let raw = color.as_ref();
        let mut out = Image::new(cam.width, cam.height, self.background);
        let n = (s * s) as u32;
        for y in 0..cam.height {
            for x in 0..cam.width {
                let mut acc = [0u32; 3];
                for dy in 0..s {
                    for dx in 0..s {
                        let p = raw[(y * s + dy) * w + x * s + dx];
                        acc[0] += (p >> 16) & 0xff;
                        acc[1] += (p >> 8) & 0xff;
                        acc[2] += p & 0xff;
                    }
                }
                let i = (y * cam.width + x) * 3;
                out.rgb[i] = (acc[0] / n) as u8;
                out.rgb[i + 1] = (acc[1] / n) as u8;
                out.rgb[i + 2] = (acc[2] / n) as u8;
            }
        }
        Ok(out)
    }
}
