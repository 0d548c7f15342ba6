//! A synthetic head in FLAME's layout: the embedded default that ships in `data/`, so that
//! training, evaluation and rendering work without the license-gated FLAME model.
//!
//! **Synthetic**: it is not FLAME and no number measured with it is comparable with a
//! published one. It has FLAME's structure — five joints (global, neck, jaw, eyes) in FLAME's
//! tree, 300 shape and 100 expression blendshapes of decreasing magnitude, 36 pose correctives,
//! a sparse joint regressor and skinning weights — on a closed surface built as a lathe of
//! cross-sections: cranium, ears, brow ridge, eye sockets with eyeballs, nose, cheeks, lips
//! with a mouth slit backed by a mouth cavity whose lower wall (the lower teeth line) moves
//! with the jaw, chin and neck. Metres, y up, z forward (the face looks along +z), +x is the
//! head's left.
//!
//! The first expression components mean something (see [`EXPRESSION_NAMES`]); the rest are
//! smooth local deformations of the face.

mod expression;
mod lathe;

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::FlameModel;
use crate::regions::{LIPS, Regions, UPPER_FACE};
use expression::expression_displacement;
use lathe::{CROWN_Y, PROFILE, column_angle, profile, relief, row_heights};

/// Meaning of the first expression components, in order.
pub const EXPRESSION_NAMES: [&str; 12] = [
    "mouth_open_without_jaw",
    "smile",
    "lip_pucker",
    "lip_press",
    "lip_corner_down",
    "brow_raise",
    "brow_furrow",
    "eye_close_left",
    "eye_close_right",
    "cheek_raise",
    "nose_wrinkle",
    "upper_lip_raise",
];

/// File stem of the shipped model; every file derived from it says "synthetic".
pub const STEM: &str = "synthetic_flame_head";

const N_SHAPE: usize = 300;
const N_EXPR: usize = 100;
const N_COLS: usize = 76;
const MOUTH_Y: f64 = -0.045;
const MOUTH_HALF_WIDTH: f64 = 0.025;
const EYE_Y: f64 = 0.030;
const EYE_X: f64 = 0.033;
const EYE_R: f64 = 0.0115;
const NECK_Z: f64 = -0.02;

/// What the generator knows about each vertex, used for weights, regions and blendshapes.
#[derive(Clone, Copy, Debug, Default)]
struct Tag {
    /// On the front (face) half.
    front: bool,
    /// +1 above the mouth slit, −1 below it (lower lip side), 0 elsewhere.
    lip_side: i8,
    /// 1 = left eye (+x), 2 = right eye, 0 = none.
    eye: u8,
    /// Part of the mouth cavity (0 none, 1 upper wall, 2 lower wall / teeth line).
    cavity: u8,
}

/// Generated model plus its regions.
pub struct SyntheticHead {
    pub model: FlameModel,
    pub regions: Regions,
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn gauss(d: f64, s: f64) -> f64 {
    (-(d * d) / (2.0 * s * s)).exp()
}

/// Builds the synthetic head. Deterministic: the same seed gives the same bytes.
pub fn generate(seed: u64) -> SyntheticHead {
    let mut b = Build::lathe();
    b.cut_mouth();
    b.tag_lips_and_eyes();
    let eye_centres = b.shape_eyes();
    let weights = b.skinning_weights();
    let jreg = b.joint_regressor(&eye_centres);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shapedirs = b.blendshapes(&mut rng);
    let posedirs = b.pose_correctives();
    let regions = b.regions();
    let n_verts = b.pos.len();
    let model = FlameModel {
        v_template: b.pos.iter().flatten().map(|&x| x as f32).collect(),
        shapedirs: shapedirs.iter().map(|&x| x as f32).collect(),
        n_shape: N_SHAPE,
        n_expr: N_EXPR,
        posedirs: posedirs.iter().map(|&x| x as f32).collect(),
        j_regressor: jreg.iter().map(|&x| x as f32).collect(),
        weights: weights.iter().map(|&x| x as f32).collect(),
        parents: vec![None, Some(0), Some(1), Some(1), Some(1)],
        faces: b.faces,
        n_verts,
        n_joints: J_COUNT,
        source: format!("synthetic FLAME-layout head (seed {seed})"),
    };
    SyntheticHead { model, regions }
}

/// Joints: global, neck, jaw, left eye, right eye (FLAME's tree).
const J_COUNT: usize = 5;

/// The head as it is built: vertices with what is known of each, faces, and the lathe's grid.
struct Build {
    pos: Vec<[f64; 3]>,
    tags: Vec<Tag>,
    faces: Vec<[u32; 3]>,
    /// Row heights and, per row, the vertex of each column.
    ys: Vec<f64>,
    grid: Vec<Vec<usize>>,
    mouth_row: usize,
    /// Index of the bottom pole.
    bottom: usize,
    /// Columns of the mouth row inside the lips, and the lower-lip vertex of each column.
    slit: Vec<usize>,
    lower_of: Vec<usize>,
}

impl Build {
    /// The lathe of cross-sections with its relief (nose, brows, sockets, lips, chin, cheeks,
    /// ears) and the two poles; no faces yet.
    fn lathe() -> Self {
        let ys = row_heights();
        let n_rows = ys.len();
        let mouth_row = ys.iter().position(|&y| y == MOUTH_Y).unwrap();
        let mut pos: Vec<[f64; 3]> = Vec::new();
        let mut tags: Vec<Tag> = Vec::new();

        // Top pole, then the grid rows.
        pos.push([0.0, CROWN_Y, PROFILE[0].4 - 0.002]);
        tags.push(Tag::default());
        let mut grid = vec![vec![0usize; N_COLS]; n_rows];
        for (i, &y) in ys.iter().enumerate() {
            let (a, bf, bb, zc) = profile(y);
            for (j, slot) in grid[i].iter_mut().enumerate() {
                let phi = column_angle(j);
                let (sn, cs) = (phi.sin(), phi.cos());
                let depth = if cs > 0.0 { bf } else { bb };
                let mut p = [a * sn, y, zc + depth * cs];
                // Outward normal of the elliptical section (horizontal).
                let (nx, nz) = (sn / a.max(1e-6), cs / depth.max(1e-6));
                let nl = (nx * nx + nz * nz).sqrt();
                let (nx, nz) = (nx / nl, nz / nl);
                let front = smoothstep(0.2, 0.55, cs);
                let side = (phi.rem_euclid(2.0 * PI) - PI).abs() - PI / 2.0; // 0 at the ears
                let d = if a > 1e-6 {
                    relief(p[0], y, front, side)
                } else {
                    0.0
                };
                p[0] += d * nx;
                p[2] += d * nz;
                *slot = pos.len();
                pos.push(p);
                tags.push(Tag {
                    front: cs > 0.35,
                    ..Tag::default()
                });
            }
        }
        let bottom = pos.len();
        pos.push([0.0, *ys.last().unwrap(), NECK_Z]);
        tags.push(Tag::default());
        Build {
            pos,
            tags,
            faces: Vec::new(),
            ys,
            grid,
            mouth_row,
            bottom,
            slit: Vec::new(),
            lower_of: Vec::new(),
        }
    }

    /// The faces of the lathe with the mouth slit open between the lips, and the mouth
    /// cavity behind it (its lower wall is the lower teeth line).
    fn cut_mouth(&mut self) {
        let (slit, lower_of) = self.open_slit();
        self.lathe_faces(&lower_of);
        self.mouth_cavity(&slit, &lower_of);
        remove_degenerate(&mut self.faces);
        self.slit = slit;
        self.lower_of = lower_of;
    }

    /// The mouth slit: the mouth row's columns inside the lips (corners included, shared),
    /// and the mouth row with a lower-lip duplicate of each vertex between the corners.
    fn open_slit(&mut self) -> (Vec<usize>, Vec<usize>) {
        let Build {
            pos, tags, grid, ..
        } = self;
        let mouth_row = self.mouth_row;
        let slit: Vec<usize> = (0..N_COLS)
            .filter(|&j| {
                let p = pos[grid[mouth_row][j]];
                p[2] > 0.0 && p[0].abs() < MOUTH_HALF_WIDTH
            })
            .collect();
        let mut lower_of = grid[mouth_row].clone();
        for &j in &slit[1..slit.len() - 1] {
            lower_of[j] = pos.len();
            pos.push(pos[grid[mouth_row][j]]);
            tags.push(Tag::default());
        }
        (slit, lower_of)
    }

    /// The lathe's faces, the row below the mouth joined to the lower-lip duplicates
    /// (`lower_of`), so the upper lip keeps the originals: the slit is open between them.
    fn lathe_faces(&mut self, lower_of: &[usize]) {
        let Build { faces, grid, .. } = self;
        let (mouth_row, bottom, n_rows) = (self.mouth_row, self.bottom, self.ys.len());
        let f = |a: usize, b: usize, c: usize| [a as u32, b as u32, c as u32];
        for j in 0..N_COLS {
            let jn = (j + 1) % N_COLS;
            faces.push(f(0, grid[0][j], grid[0][jn]));
            faces.push(f(bottom, grid[n_rows - 1][jn], grid[n_rows - 1][j]));
        }
        for i in 0..n_rows - 1 {
            let top = if i == mouth_row {
                lower_of
            } else {
                &grid[i][..]
            };
            for j in 0..N_COLS {
                let jn = (j + 1) % N_COLS;
                let (a, b, c, d) = (top[j], top[jn], grid[i + 1][j], grid[i + 1][jn]);
                faces.push(f(a, c, b));
                faces.push(f(b, c, d));
            }
        }
    }

    /// The mouth cavity: inner copies of the upper and lower lip edges, closed by a back wall.
    fn mouth_cavity(&mut self, slit: &[usize], lower_of: &[usize]) {
        let mouth_row = self.mouth_row;
        let edge = |b: &Build, j: usize| b.pos[b.grid[mouth_row][j]];
        let (j0, j1) = (slit[0], slit[slit.len() - 1]); // corners, shared
        let corner_in = |p: [f64; 3]| [p[0] * 0.8, p[1], p[2] - 0.012];
        let ci0 = self.cavity_vertex(corner_in(edge(self, j0)), 1);
        let ci1 = self.cavity_vertex(corner_in(edge(self, j1)), 1);
        let mut upper_in = vec![ci0];
        let mut lower_in = vec![ci0];
        for &j in &slit[1..slit.len() - 1] {
            let p = edge(self, j);
            // The walls part less towards the corners: a rounded opening, not a box.
            let open = 0.004 * (1.0 - (p[0] / MOUTH_HALF_WIDTH).powi(2)).max(0.0).sqrt();
            upper_in.push(self.cavity_vertex([p[0] * 0.85, p[1] + open, p[2] - 0.010], 1));
            lower_in.push(self.cavity_vertex([p[0] * 0.85, p[1] - open, p[2] - 0.010], 2));
        }
        upper_in.push(ci1);
        lower_in.push(ci1);
        let upper_edge: Vec<usize> = slit.iter().map(|&j| self.grid[mouth_row][j]).collect();
        let lower_edge: Vec<usize> = slit.iter().map(|&j| lower_of[j]).collect();
        let f = |a: usize, b: usize, c: usize| [a as u32, b as u32, c as u32];
        // Orientation: the outer faces use U_k→U_{k+1} above the slit and L_{k+1}→L_k below it, so
        // the cavity walls take the reverse edges; corners are shared, and the degenerate
        // triangles they produce are dropped.
        for k in 0..slit.len() - 1 {
            // The quad between an edge's step k → k + 1 and the cavity's.
            let quad =
                |edge: &[usize], inner: &[usize]| (edge[k], edge[k + 1], inner[k], inner[k + 1]);
            let (u0, u1, ui0, ui1) = quad(&upper_edge, &upper_in);
            let (l0, l1, li0, li1) = quad(&lower_edge, &lower_in);
            self.faces.extend([
                f(u1, u0, ui0),
                f(u1, ui0, ui1),
                f(l0, l1, li0),
                f(li0, l1, li1),
                f(ui1, ui0, li0),
                f(ui1, li0, li1),
            ]);
        }
    }

    /// A vertex of the mouth cavity's wall `wall` (1 upper, 2 lower); its index.
    fn cavity_vertex(&mut self, p: [f64; 3], wall: u8) -> usize {
        self.pos.push(p);
        self.tags.push(Tag {
            cavity: wall,
            ..Tag::default()
        });
        self.pos.len() - 1
    }

    /// Lip sides (upper +1, lower −1) and eye membership of every vertex.
    fn tag_lips_and_eyes(&mut self) {
        let Build {
            pos,
            tags,
            grid,
            slit,
            lower_of,
            ..
        } = self;
        let mouth_row = self.mouth_row;
        for &j in slit.iter() {
            tags[grid[mouth_row][j]].lip_side = 1;
            tags[lower_of[j]].lip_side = -1;
        }
        for (i, row) in grid.iter().enumerate() {
            for &v in row {
                let p = pos[v];
                if p[2] > 0.04
                    && p[0].abs() < MOUTH_HALF_WIDTH + 0.006
                    && (p[1] - MOUTH_Y).abs() < 0.016
                {
                    if i < mouth_row {
                        tags[v].lip_side = 1;
                    } else if i > mouth_row {
                        tags[v].lip_side = -1;
                    }
                }
                for (e, sx) in [(1u8, 1.0), (2u8, -1.0)] {
                    if p[2] > 0.0 && eye_opening(p[0] - sx * EYE_X, p[1] - EYE_Y) < 1.0 {
                        tags[v].eye = e;
                    }
                }
            }
        }
    }

    /// Eyeballs (caps of spheres behind the sockets) and the lids over them; the centres.
    fn shape_eyes(&mut self) -> [[f64; 3]; 2] {
        let Build { pos, tags, .. } = self;
        let n_verts = pos.len();
        // Eyeballs: caps of spheres of radius EYE_R centred behind the socket surface.
        let mut eye_centres = [[0.0f64; 3]; 2];
        for e in 0..2 {
            let sx = if e == 0 { 1.0 } else { -1.0 };
            let members: Vec<usize> = (0..n_verts)
                .filter(|&v| tags[v].eye == e as u8 + 1)
                .collect();
            let zs = members.iter().map(|&v| pos[v][2]).fold(f64::MIN, f64::max);
            let c = [sx * EYE_X, EYE_Y, zs - EYE_R * 0.55];
            for &v in &members {
                let (dx, dy) = (pos[v][0] - c[0], pos[v][1] - c[1]);
                let dz = (EYE_R * EYE_R - dx * dx - dy * dy).max(0.0).sqrt();
                pos[v][2] = c[2] + dz;
            }
            eye_centres[e] = c;
            // Eyelids: the skin around the opening rises onto the eyeball's sphere (1.2 mm above
            // it), so lids cover its top and bottom and only an almond of the eyeball shows.
            for v in 0..n_verts {
                let (dx, dy) = (pos[v][0] - c[0], pos[v][1] - c[1]);
                let a = eye_opening(dx, dy);
                let r2 = dx * dx + dy * dy;
                if tags[v].eye == 0
                    && tags[v].cavity == 0
                    && pos[v][2] > 0.0
                    && a < 2.4
                    && r2 < EYE_R * EYE_R
                {
                    let lid = c[2] + (EYE_R * EYE_R - r2).sqrt() + 0.0012;
                    let w = 1.0 - smoothstep(1.0, 2.4, a);
                    pos[v][2] += w * (lid - pos[v][2]).max(0.0);
                }
            }
        }
        eye_centres
    }

    /// Skinning weights per vertex and joint.
    fn skinning_weights(&self) -> Vec<f64> {
        let (pos, tags, n_verts, j_count) = (&self.pos, &self.tags, self.pos.len(), J_COUNT);
        // Skinning weights: global (neck base), neck (head), jaw, eyes.
        let mut weights = vec![0.0f64; n_verts * j_count];
        for v in 0..n_verts {
            let p = pos[v];
            let t = tags[v];
            let w_global = smoothstep(-0.125, -0.165, p[1]);
            // The jaw line: the mouth at the centre, rising towards the joints under the ears.
            let h = MOUTH_Y + (0.040 * smoothstep(0.026, 0.075, p[0].abs()));
            let width = 0.0025 + 0.012 * smoothstep(0.02, 0.06, p[0].abs());
            let mut w_jaw = smoothstep(0.0, 1.0, (h - p[1]) / width)
                * smoothstep(-0.035, 0.0, p[2])
                * (1.0 - smoothstep(-0.098, -0.118, p[1]));
            if t.lip_side == 1 || t.cavity == 1 {
                w_jaw = 0.0;
            }
            if t.cavity == 2 {
                w_jaw = 1.0;
            }
            if t.lip_side == -1 {
                // The lower lip follows the jaw less towards the corners (fully 12 mm below the
                // slit): the mouth opens to an oval instead of a box.
                let corner = (1.0 - (p[0] / MOUTH_HALF_WIDTH).powi(2)).max(0.0).sqrt();
                let below = smoothstep(0.0, 0.012, MOUTH_Y - p[1]);
                w_jaw = (0.35 + 0.65 * corner) * (1.0 - below) + below;
            }
            w_jaw *= 1.0 - w_global;
            let mut w = [w_global, 1.0 - w_global - w_jaw, w_jaw, 0.0, 0.0];
            if t.eye > 0 {
                w = [0.0; 5];
                w[2 + t.eye as usize] = 1.0;
            }
            weights[v * j_count..(v + 1) * j_count].copy_from_slice(&w);
        }
        weights
    }

    /// The joint regressor: rings and groups of vertices whose weighted mean is each joint.
    fn joint_regressor(&self, eye_centres: &[[f64; 3]; 2]) -> Vec<f64> {
        let (pos, tags, grid, ys) = (&self.pos, &self.tags, &self.grid, &self.ys);
        let (n_verts, n_rows, j_count) = (pos.len(), ys.len(), J_COUNT);
        // Joint regressor: rings and groups of vertices whose weighted mean is the joint.
        let mut jreg = vec![0.0f64; j_count * n_verts];
        let ring_row = |y: f64| {
            (0..n_rows)
                .min_by(|&a, &b| (ys[a] - y).abs().total_cmp(&(ys[b] - y).abs()))
                .unwrap()
        };
        for (jn, y) in [(0usize, -0.165), (1, -0.112)] {
            let row = &grid[ring_row(y)];
            for &v in row {
                jreg[jn * n_verts + v] = 1.0 / row.len() as f64;
            }
        }
        // Jaw: on the midline between the temporomandibular joints, from the vertices near them.
        let tmj = [0.066, -0.004, -0.004];
        let dist = |v: usize, sx: f64| {
            let p = pos[v];
            (p[0] - sx * tmj[0])
                .hypot(p[1] - tmj[1])
                .hypot(p[2] - tmj[2])
        };
        let mut near_tmj = Vec::new();
        for sx in [1.0, -1.0] {
            let mut side: Vec<usize> = (0..n_verts)
                .filter(|&v| tags[v].eye == 0 && tags[v].cavity == 0 && pos[v][0] * sx > 0.0)
                .collect();
            side.sort_by(|&a, &b| dist(a, sx).total_cmp(&dist(b, sx)));
            near_tmj.extend_from_slice(&side[..6]);
        }
        let jaw_centre = [0.0, tmj[1], tmj[2]];
        regress_to(
            &mut jreg[2 * n_verts..3 * n_verts],
            pos,
            &near_tmj,
            jaw_centre,
        );
        // Eyes: the centre of each eyeball from its cap's vertices.
        for e in 0..2 {
            let members: Vec<usize> = (0..n_verts)
                .filter(|&v| tags[v].eye == e as u8 + 1)
                .collect();
            regress_to(
                &mut jreg[(3 + e) * n_verts..(4 + e) * n_verts],
                pos,
                &members,
                eye_centres[e],
            );
        }
        jreg
    }

    /// Shape (smooth global fields) and expression (the named components, then local
    /// bumps) blendshapes, `(V·3, 400)` row-major.
    fn blendshapes(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let (pos, tags, n_verts) = (&self.pos, &self.tags, self.pos.len());
        let k = N_SHAPE + N_EXPR;
        let mut shapedirs = vec![0.0f64; n_verts * 3 * k];
        // Shape: smooth global fields, magnitude falling with the index.
        for s in 0..N_SHAPE {
            let amp = 0.008 * (s as f64 + 1.0).powf(-0.6);
            let freq = 3.0 + 10.0 * (s as f64 / N_SHAPE as f64).sqrt();
            let waves: Vec<([f64; 3], [f64; 3], f64)> = (0..3)
                .map(|_| {
                    let dir = unit(rng);
                    let disp = unit(rng);
                    (dir, disp, rng.gen_range(0.0..2.0 * PI))
                })
                .collect();
            for v in 0..n_verts {
                let p = pos[v];
                for (dir, disp, ph) in &waves {
                    let arg = freq * (dir[0] * p[0] + dir[1] * p[1] + dir[2] * p[2]) + ph;
                    let g = amp * arg.cos() / 3f64.sqrt();
                    for c in 0..3 {
                        shapedirs[(v * 3 + c) * k + s] += g * disp[c];
                    }
                }
            }
        }
        // Expression: the named components, then smooth local bumps on the face.
        for e in 0..N_EXPR {
            let col = N_SHAPE + e;
            let bumps: Vec<([f64; 2], [f64; 3], f64, f64)> = (0..2)
                .map(|_| {
                    let centre = [rng.gen_range(-0.05..0.05), rng.gen_range(-0.075..0.06)];
                    (
                        centre,
                        unit(rng),
                        rng.gen_range(0.008..0.02),
                        0.003 * ((e as f64) - 10.0).max(1.0).powf(-0.5),
                    )
                })
                .collect();
            for v in 0..n_verts {
                let d = expression_displacement(e, pos[v], tags[v], &bumps);
                for c in 0..3 {
                    shapedirs[(v * 3 + c) * k + col] = d[c];
                }
            }
        }
        shapedirs
    }

    /// Pose correctives: cheeks draw in and the under-chin folds as the jaw opens; the
    /// throat bulges as the neck bends forward.
    fn pose_correctives(&self) -> Vec<f64> {
        let (pos, n_verts, j_count) = (&self.pos, self.pos.len(), J_COUNT);
        // Pose correctives: cheeks draw in and the under-chin folds as the jaw opens; the throat
        // bulges as the neck bends forward.
        let p_count = 9 * (j_count - 1);
        let mut posedirs = vec![0.0f64; n_verts * 3 * p_count];
        for v in 0..n_verts {
            let p = pos[v];
            let cheek = gauss(p[0].abs() - 0.055, 0.012)
                * gauss(p[1] + 0.03, 0.015)
                * smoothstep(0.0, 0.04, p[2])
                * (1.0 - smoothstep(-0.02, -0.005, p[1]));
            let under_chin = gauss(p[1] + 0.092, 0.01) * smoothstep(0.0, 0.04, p[2]);
            // Jaw feature R[1][2] − 0 = −sin θ: index 9 + 1·3 + 2.
            let jf = 9 + 5;
            posedirs[(v * 3) * p_count + jf] += 0.006 * cheek * p[0].signum();
            posedirs[(v * 3 + 2) * p_count + jf] += -0.004 * under_chin;
            // Neck feature R[1][2] (pitch forward): index 0 + 5.
            let throat = gauss(p[1] + 0.12, 0.015) * smoothstep(-0.01, 0.03, p[2]);
            posedirs[(v * 3 + 2) * p_count + 5] += -0.01 * throat;
        }
        posedirs
    }

    /// The region lists that ship beside the head.
    fn regions(&self) -> Regions {
        let (pos, tags, n_verts) = (&self.pos, &self.tags, self.pos.len());
        let mut regions = Regions::default();
        let lips: Vec<usize> = (0..n_verts)
            .filter(|&v| {
                let p = pos[v];
                tags[v].cavity == 0
                    && tags[v].eye == 0
                    && p[2] > 0.04
                    && p[0].abs() < MOUTH_HALF_WIDTH + 0.005
                    && (p[1] - MOUTH_Y).abs() < 0.014
            })
            .collect();
        let upper: Vec<usize> = (0..n_verts)
            .filter(|&v| {
                let p = pos[v];
                tags[v].cavity == 0
                    && p[2] > 0.03
                    && p[1] > 0.0
                    && p[1] < 0.085
                    && p[0].abs() < 0.07
            })
            .collect();
        regions.insert(LIPS, lips);
        regions.insert(UPPER_FACE, upper);
        for (name, e) in [("left_eyeball", 1u8), ("right_eyeball", 2u8)] {
            regions.insert(name, (0..n_verts).filter(|&v| tags[v].eye == e).collect());
        }
        regions.insert(
            "mouth_cavity",
            (0..n_verts).filter(|&v| tags[v].cavity > 0).collect(),
        );
        regions.insert(
            "lower_teeth_line",
            (0..n_verts).filter(|&v| tags[v].cavity == 2).collect(),
        );
        regions.insert(
            "face",
            (0..n_verts)
                .filter(|&v| tags[v].front && pos[v][1] > -0.095 && pos[v][1] < 0.075)
                .collect(),
        );
        regions
    }
}

/// Distance in units of the eye opening's half-axes: below 1 is inside the almond (the visible
/// eyeball), 1 at the lid margin.
fn eye_opening(dx: f64, dy: f64) -> f64 {
    ((dx / EYE_R).powi(2) + (dy / (0.62 * EYE_R)).powi(2)).sqrt()
}

fn unit(rng: &mut ChaCha8Rng) -> [f64; 3] {
    loop {
        let v: [f64; 3] = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 0.1 && n <= 1.0 {
            return [v[0] / n, v[1] / n, v[2] / n];
        }
    }
}

/// Minimum-norm weights over `members` (summing to one) whose weighted mean of positions is
/// exactly `target`: the joint then follows the surface under any shape change.
fn regress_to(row: &mut [f64], pos: &[[f64; 3]], members: &[usize], target: [f64; 3]) {
    let n = members.len() as f64;
    // w = u + Mᵀ (M Mᵀ)⁻¹ (b − M u), M = [positions; ones] (4 × n), u uniform.
    let m = |r: usize, v: usize| if r < 3 { pos[v][r] } else { 1.0 };
    let mut mu = [0.0f64; 4];
    let mut mmt = [[0.0f64; 4]; 4];
    for &v in members {
        for r in 0..4 {
            mu[r] += m(r, v) / n;
            for c in 0..4 {
                mmt[r][c] += m(r, v) * m(c, v);
            }
        }
    }
    let rhs = [target[0] - mu[0], target[1] - mu[1], target[2] - mu[2], 0.0];
    let lambda = solve4(mmt, rhs);
    for &v in members {
        row[v] = 1.0 / n + (0..4).map(|r| m(r, v) * lambda[r]).sum::<f64>();
    }
}

fn solve4(mut a: [[f64; 4]; 4], mut b: [f64; 4]) -> [f64; 4] {
    for c in 0..4 {
        let p = (c..4)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        for r in 0..4 {
            if r != c {
                let f = a[r][c] / a[c][c];
                for k in 0..4 {
                    a[r][k] -= f * a[c][k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    [
        b[0] / a[0][0],
        b[1] / a[1][1],
        b[2] / a[2][2],
        b[3] / a[3][3],
    ]
}

fn remove_degenerate(faces: &mut Vec<[u32; 3]>) {
    faces.retain(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn closed_oriented_surface() {
        let head = generate(0);
        let m = &head.model;
        m.validate(std::path::Path::new("synthetic")).unwrap();
        // Every directed edge appears once and its reverse once: closed and consistently oriented.
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1, "edge {a}-{b} used {n} times in one direction");
            assert_eq!(
                edges.get(&(b, a)),
                Some(&1),
                "edge {a}-{b} has no twin: surface not closed"
            );
        }
        // Outward orientation: positive signed volume.
        let p = |i: u32| {
            let i = i as usize * 3;
            [
                m.v_template[i] as f64,
                m.v_template[i + 1] as f64,
                m.v_template[i + 2] as f64,
            ]
        };
        let vol: f64 = m
            .faces
            .iter()
            .map(|f| {
                let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
                (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]))
                    / 6.0
            })
            .sum();
        assert!(vol > 1e-3 && vol < 5e-3, "head volume {vol} m³");
    }

    #[test]
    fn weights_regressor_and_joints_are_plausible() {
        let m = generate(0).model;
        for v in 0..m.n_verts {
            let s: f32 = m.weights[v * 5..v * 5 + 5].iter().sum();
            assert!(
                (s - 1.0).abs() < 1e-5 && m.weights[v * 5..v * 5 + 5].iter().all(|&w| w >= 0.0)
            );
        }
        for j in 0..5 {
            let s: f32 = m.j_regressor[j * m.n_verts..(j + 1) * m.n_verts]
                .iter()
                .sum();
            assert!((s - 1.0).abs() < 1e-4, "regressor row {j} sums to {s}");
        }
        let j = m.template_joints();
        assert!(
            j[0][1] < j[1][1] && j[1][1] < j[2][1],
            "global below neck below jaw"
        );
        assert!(j[3][0] > 0.02 && j[4][0] < -0.02, "eyes left and right");
        assert!((j[3][1] - EYE_Y as f32).abs() < 1e-5 && j[2][0].abs() < 1e-5);
    }

    fn face_normal(v: &[f64], f: [u32; 3]) -> [f64; 3] {
        let p = |i: u32| {
            [
                v[i as usize * 3],
                v[i as usize * 3 + 1],
                v[i as usize * 3 + 2],
            ]
        };
        let (a, b, c) = (p(f[0]), p(f[1]), p(f[2]));
        let (u, w) = (
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let n = [
            u[1] * w[2] - u[2] * w[1],
            u[2] * w[0] - u[0] * w[2],
            u[0] * w[1] - u[1] * w[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-30);
        [n[0] / l, n[1] / l, n[2] / l]
    }

    fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    /// The template with expression components `e` set to `w` each.
    fn deformed(m: &FlameModel, comps: &[(usize, f64)]) -> Vec<f64> {
        let k = m.n_shape + m.n_expr;
        (0..m.n_verts * 3)
            .map(|i| {
                m.v_template[i] as f64
                    + comps
                        .iter()
                        .map(|&(e, w)| w * m.shapedirs[i * k + m.n_shape + e] as f64)
                        .sum::<f64>()
            })
            .collect()
    }

    #[test]
    fn cranium_is_smooth() {
        // Largest angle between neighbouring faces over the cranium (y > 7 cm): the lathe's
        // sections are C¹ in height (a per-segment smoothstep made terraces: 43.7°).
        let m = generate(0).model;
        let v: Vec<f64> = m.v_template.iter().map(|&x| x as f64).collect();
        let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
        for (fi, f) in m.faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                by_edge.entry((a.min(b), a.max(b))).or_default().push(fi);
            }
        }
        let mut worst = 0.0f64;
        for (&(a, b), fs) in &by_edge {
            let y = (v[a as usize * 3 + 1] + v[b as usize * 3 + 1]) / 2.0;
            if y > 0.07 && fs.len() == 2 {
                let c = dot(
                    face_normal(&v, m.faces[fs[0]]),
                    face_normal(&v, m.faces[fs[1]]),
                );
                worst = worst.max(c.clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        assert!(worst < 15.0, "cranium has a {worst:.1}° crease");
    }

    #[test]
    fn brows_deform_without_folding() {
        // Raised, furrowed and lowered brows at three units: no face of the upper face turns
        // by more than 60° (signum in the furrow folded the skin at the midline: 180°).
        let head = generate(0);
        let m = &head.model;
        let upper: std::collections::HashSet<usize> = head
            .regions
            .get(UPPER_FACE)
            .unwrap()
            .iter()
            .copied()
            .collect();
        let rest: Vec<f64> = m.v_template.iter().map(|&x| x as f64).collect();
        for comps in [
            vec![(5, 3.0)],
            vec![(6, 3.0)],
            vec![(5, 3.0), (6, 3.0)],
            vec![(5, -3.0), (6, -3.0)],
        ] {
            let v = deformed(m, &comps);
            for f in &m.faces {
                if f.iter().all(|&i| upper.contains(&(i as usize))) {
                    let c = dot(face_normal(&rest, *f), face_normal(&v, *f));
                    assert!(c > 0.5, "{comps:?} folds face {f:?} (cos {c:.2})");
                }
            }
        }
    }

    #[test]
    fn lips_meet_at_rest_and_lids_cover_the_eyeballs() {
        let head = generate(0);
        let m = &head.model;
        let v = |i: usize| {
            [
                m.v_template[i * 3] as f64,
                m.v_template[i * 3 + 1] as f64,
                m.v_template[i * 3 + 2] as f64,
            ]
        };
        // Closed mouth: every lower-lip vertex of the slit sits on an upper-lip vertex.
        let lips = head.regions.get(LIPS).unwrap();
        let on_slit: Vec<usize> = lips
            .iter()
            .copied()
            .filter(|&i| (v(i)[1] - MOUTH_Y).abs() < 1e-6)
            .collect();
        // Each inner slit vertex of the upper lip has a lower-lip twin at the same place,
        // across (almost) the mouth's whole width.
        let twinned: Vec<usize> = on_slit
            .iter()
            .copied()
            .filter(|&i| {
                on_slit
                    .iter()
                    .any(|&j| j != i && (0..3).all(|c| (v(i)[c] - v(j)[c]).abs() < 1e-7))
            })
            .collect();
        let reach = twinned.iter().map(|&i| v(i)[0].abs()).fold(0.0, f64::max);
        assert!(
            twinned.len() >= 20,
            "{} twinned slit vertices",
            twinned.len()
        );
        assert!(
            reach > 0.8 * MOUTH_HALF_WIDTH,
            "the lips meet out to {reach} m"
        );
        // Lids: above and below the opening the skin stands in front of the eyeball's sphere,
        // so only an almond of the eyeball shows (2–6 mm tall, 20–26 mm wide).
        for name in ["left_eyeball", "right_eyeball"] {
            let eye = head.regions.get(name).unwrap();
            let ys: Vec<f64> = eye.iter().map(|&i| v(i)[1]).collect();
            let xs: Vec<f64> = eye.iter().map(|&i| v(i)[0]).collect();
            let span = |a: &[f64]| {
                a.iter().cloned().fold(f64::MIN, f64::max)
                    - a.iter().cloned().fold(f64::MAX, f64::min)
            };
            assert!(
                span(&ys) > 0.008 && span(&ys) < 0.0145,
                "{name}: {} m tall",
                span(&ys)
            );
            assert!(
                span(&xs) > 0.018 && span(&xs) < 0.024,
                "{name}: {} m wide",
                span(&xs)
            );
            assert!(span(&xs) > 1.4 * span(&ys), "{name}: an almond, not a disc");
        }
    }

    #[test]
    fn deterministic() {
        assert_eq!(generate(3).model, generate(3).model);
        assert_ne!(generate(3).model.shapedirs, generate(4).model.shapedirs);
    }
}
