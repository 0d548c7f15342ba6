//! FLAME's forward pass on a burn device: blendshapes, Rodrigues, pose correctives,
//! joint regression, kinematic chain and linear blend skinning, batched.

use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

use crate::model::{EXPR_DIM, FRAME_DIM, FlameError, FlameModel, JAW_JOINT};

/// A FLAME model's arrays as tensors on one device, ready for batched forward passes.
#[derive(Debug, Clone)]
pub struct FlameLayer {
    /// `(1, 3·V)`, coordinate-major (all x, then all y, then all z), so skinning runs as
    /// large `(3J × 4) · (4 × V)` products with no transposes.
    template: Tensor<2>,
    /// `(K, 3·V)` coordinate-major, shape components first.
    shapedirs: Tensor<2>,
    /// `(9(J−1), 3·V)` coordinate-major.
    posedirs: Tensor<2>,
    /// Joints of the template, `(1, J·3)`, and their blendshapes `(K, J·3)`: the regressor is
    /// linear, so joints of the shaped head are regressed once here, not per call.
    joints_template: Tensor<2>,
    joints_dirs: Tensor<2>,
    /// `(1, J, 1, V)`
    weights: Tensor<4>,
    parents: Vec<Option<usize>>,
    n_shape: usize,
    n_expr: usize,
    n_verts: usize,
    n_joints: usize,
    device: Device,
    /// The sequence path ([`Self::decode_sequence_host`]), when the kinematic tree allows it.
    jaw_only: Option<JawOnly>,
}

/// What decoding a `[expression | jaw]` sequence needs when every joint but the jaw keeps
/// zero pose and no joint hangs below the jaw: then each non-jaw joint's skinning transform
/// is the identity and only the jaw's pose correctives are non-zero, so a frame is one row
/// of a `(T, 100 + 9) · (100 + 9, 3V)` product plus a per-vertex jaw blend — the same LBS,
/// without the work whose result is known to be zero.
#[derive(Debug, Clone)]
struct JawOnly {
    /// `(100 + 9, 3·V)` coordinate-major, on the host: the first 100 expression blendshapes,
    /// then the jaw's 9 pose-corrective rows.
    dirs: Vec<f32>,
    /// Per vertex: the sum of its skinning weights, and its jaw weight.
    weight_sum: Vec<f32>,
    jaw_weight: Vec<f32>,
    /// The jaw joint's rest position: template `(3,)` and its blendshapes `(K, 3)`.
    jaw_template: [f32; 3],
    jaw_dirs: Vec<f32>,
    /// Host copies, coordinate-major: the template `(3V,)` and the shape blendshapes
    /// `(n_shape, 3V)`.
    template: Vec<f32>,
    shapedirs: Vec<f32>,
}

fn tensor2(data: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// `(V·3) × n`, vertex-major rows → `n × (3·V)`, coordinate-major columns.
fn to_coord_major(src: &[f32], v: usize, n: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; 3 * v * n];
    for vi in 0..v {
        for c in 0..3 {
            let row = &src[(vi * 3 + c) * n..(vi * 3 + c + 1) * n];
            for (k, &x) in row.iter().enumerate() {
                out[k * 3 * v + c * v + vi] = x;
            }
        }
    }
    out
}

/// The joint regression of the template `(J·3)` and of each blendshape `(K × J·3)`, in f64
/// for accuracy.
fn regressed_joints(model: &FlameModel) -> (Vec<f32>, Vec<f64>) {
    let (v, j) = (model.n_verts, model.n_joints);
    let k = model.n_shape + model.n_expr;
    let mut jt = vec![0.0f32; j * 3];
    let mut jd = vec![0.0f64; k * j * 3];
    for ji in 0..j {
        let mut acc = [0.0f64; 3];
        for vi in 0..v {
            let w = model.j_regressor[ji * v + vi] as f64;
            if w == 0.0 {
                continue;
            }
            for c in 0..3 {
                acc[c] += w * model.v_template[vi * 3 + c] as f64;
                let row = &model.shapedirs[(vi * 3 + c) * k..(vi * 3 + c + 1) * k];
                for (ki, &s) in row.iter().enumerate() {
                    jd[ki * j * 3 + ji * 3 + c] += w * s as f64;
                }
            }
        }
        for c in 0..3 {
            jt[ji * 3 + c] = acc[c] as f32;
        }
    }
    (jt, jd)
}

/// The jaw-only fast path's data, when the model has it: a jaw joint with no joint below it
/// and FLAME's expression components.
fn jaw_only(
    model: &FlameModel,
    shapedirs_cm: &[f32],
    posedirs_cm: &[f32],
    jt: &[f32],
    jd: &[f64],
) -> Option<JawOnly> {
    let (v, j) = (model.n_verts, model.n_joints);
    let k = model.n_shape + model.n_expr;
    let below_jaw = (0..j).any(|i| {
        let mut p = model.parents[i];
        while let Some(q) = p {
            if q == JAW_JOINT {
                return true;
            }
            p = model.parents[q];
        }
        false
    });
    if !(j > JAW_JOINT && model.n_expr >= EXPR_DIM && !below_jaw) {
        return None;
    }
    let row = 3 * v;
    let e0 = model.n_shape * row;
    let p0 = (JAW_JOINT - 1) * 9 * row;
    let mut dirs = shapedirs_cm[e0..e0 + EXPR_DIM * row].to_vec();
    dirs.extend_from_slice(&posedirs_cm[p0..p0 + 9 * row]);
    Some(JawOnly {
        dirs,
        weight_sum: (0..v)
            .map(|vi| model.weights[vi * j..(vi + 1) * j].iter().sum())
            .collect(),
        jaw_weight: (0..v).map(|vi| model.weights[vi * j + JAW_JOINT]).collect(),
        jaw_template: [
            jt[JAW_JOINT * 3],
            jt[JAW_JOINT * 3 + 1],
            jt[JAW_JOINT * 3 + 2],
        ],
        template: to_coord_major(&model.v_template, v, 1),
        shapedirs: shapedirs_cm[..model.n_shape * row].to_vec(),
        jaw_dirs: (0..k)
            .flat_map(|ki| (0..3).map(move |c| (ki, c)))
            .map(|(ki, c)| jd[ki * j * 3 + JAW_JOINT * 3 + c] as f32)
            .collect(),
    })
}

impl FlameLayer {
    pub fn new(model: &FlameModel, device: &Device) -> Self {
        let (v, j) = (model.n_verts, model.n_joints);
        let k = model.n_shape + model.n_expr;
        let p = model.n_pose_basis();
        let (jt, jd) = regressed_joints(model);
        let posedirs_cm = to_coord_major(&model.posedirs, v, p);
        let shapedirs_cm = to_coord_major(&model.shapedirs, v, k);
        let jaw_only = jaw_only(model, &shapedirs_cm, &posedirs_cm, &jt, &jd);
        let mut w = vec![0.0f32; j * v];
        for vi in 0..v {
            for ji in 0..j {
                w[ji * v + vi] = model.weights[vi * j + ji];
            }
        }
        Self {
            jaw_only,
            template: tensor2(to_coord_major(&model.v_template, v, 1), [1, 3 * v], device),
            shapedirs: tensor2(shapedirs_cm, [k, 3 * v], device),
            posedirs: tensor2(posedirs_cm, [p, 3 * v], device),
            joints_template: tensor2(jt, [1, j * 3], device),
            joints_dirs: tensor2(jd.iter().map(|&x| x as f32).collect(), [k, j * 3], device),
            weights: Tensor::from_data(TensorData::new(w, [1, j, 1, v]), device),
            parents: model.parents.clone(),
            n_shape: model.n_shape,
            n_expr: model.n_expr,
            n_verts: v,
            n_joints: j,
            device: device.clone(),
        }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn n_verts(&self) -> usize {
        self.n_verts
    }

    pub fn n_joints(&self) -> usize {
        self.n_joints
    }

    pub fn n_shape(&self) -> usize {
        self.n_shape
    }

    pub fn n_expr(&self) -> usize {
        self.n_expr
    }

    /// (B, n_shape), (B, n_expr), (B, 3J) axis-angle → vertices coordinate-major (B, 3, V)
    /// and joints (B, J, 3). The layout the computation produces; [`Self::forward`] transposes.
    pub fn forward_coord_major(
        &self,
        shape: Tensor<2>,
        expression: Tensor<2>,
        pose: Tensor<2>,
    ) -> (Tensor<3>, Tensor<3>) {
        let [b, _] = pose.dims();
        let (v, j) = (self.n_verts, self.n_joints);
        let betas = Tensor::cat(vec![shape, expression], 1); // (B, K)
        let v_shaped = betas.clone().matmul(self.shapedirs.clone()) + self.template.clone(); // (B, V·3)
        let joints = (betas.matmul(self.joints_dirs.clone()) + self.joints_template.clone())
            .reshape([b, j, 3]);

        let rot = rodrigues(pose.reshape([b * j, 3])).reshape([b, j, 3, 3]);
        let v_posed = if j > 1 {
            let eye: Tensor<2> = Tensor::eye(3, &self.device);
            let eye = eye.reshape([1, 1, 3, 3]);
            let feat = (rot.clone().slice([0..b, 1..j]) - eye).reshape([b, 9 * (j - 1)]);
            v_shaped + feat.matmul(self.posedirs.clone())
        } else {
            v_shaped
        };

        // World transforms down the kinematic chain, as (B, 4, 4) per joint.
        let bottom = Tensor::<2>::from_data(
            TensorData::new(vec![0.0f32, 0.0, 0.0, 1.0], [1, 4]),
            &self.device,
        )
        .reshape([1, 1, 4])
        .repeat_dim(0, b);
        let mut world: Vec<Tensor<3>> = Vec::with_capacity(j);
        for i in 0..j {
            let r = rot.clone().slice([0..b, i..i + 1]).reshape([b, 3, 3]);
            let ji = joints.clone().slice([0..b, i..i + 1]).reshape([b, 3, 1]);
            let t = match self.parents[i] {
                None => ji,
                Some(p) => ji - joints.clone().slice([0..b, p..p + 1]).reshape([b, 3, 1]),
            };
            let local = Tensor::cat(vec![Tensor::cat(vec![r, t], 2), bottom.clone()], 1);
            let w = match self.parents[i] {
                None => local,
                Some(p) => world[p].clone().matmul(local),
            };
            world.push(w);
        }
        let world = Tensor::stack::<4>(world, 1); // (B, J, 4, 4)
        let posed_joints = world
            .clone()
            .slice([0..b, 0..j, 0..3, 3..4])
            .reshape([b, j, 3]);
        // Relative transforms: remove each joint's rest position.
        let rest = joints.reshape([b, j, 3, 1]);
        let rest_h = Tensor::cat(vec![rest, Tensor::zeros([b, j, 1, 1], &self.device)], 2);
        let offset = world.clone().matmul(rest_h); // (B, J, 4, 1)
        let zeros = Tensor::zeros([b, j, 4, 3], &self.device);
        let rel = world - Tensor::cat(vec![zeros, offset], 3);

        // Skinning: v' = Σ_j w_vj A_j [v; 1], all joints in one (3J × 4) · (4 × V) product.
        let a = rel.slice([0..b, 0..j, 0..3, 0..4]).reshape([b, 3 * j, 4]);
        let vh = Tensor::cat(
            vec![
                v_posed.reshape([b, 3, v]),
                Tensor::ones([b, 1, v], &self.device),
            ],
            1,
        );
        let per_joint = a.matmul(vh).reshape([b, j, 3, v]);
        let verts = (per_joint * self.weights.clone())
            .sum_dim(1)
            .reshape([b, 3, v]);
        (verts, posed_joints)
    }

    /// (B, n_shape), (B, n_expr), (B, 3J) axis-angle → vertices (B, V, 3) and joints (B, J, 3).
    pub fn forward_with_joints(
        &self,
        shape: Tensor<2>,
        expression: Tensor<2>,
        pose: Tensor<2>,
    ) -> (Tensor<3>, Tensor<3>) {
        let (verts, joints) = self.forward_coord_major(shape, expression, pose);
        (verts.swap_dims(1, 2), joints)
    }

    /// (B, n_shape), (B, n_expr), (B, 3J) → vertices (B, V, 3).
    pub fn forward(&self, shape: Tensor<2>, expression: Tensor<2>, pose: Tensor<2>) -> Tensor<3> {
        self.forward_with_joints(shape, expression, pose).0
    }

    /// What every sequence decode checks: `(T, d)` parameters with `d = 103`, a model with
    /// the 100 expression components and a jaw joint, a shape of at most `n_shape` values.
    fn check_sequence(&self, d: usize, s: usize) -> Result<(), FlameError> {
        let input = |reason: String| FlameError::Input {
            what: "face parameters".into(),
            reason,
        };
        if d != FRAME_DIM {
            return Err(input(format!(
                "expected (T, {FRAME_DIM}) = [expression 100 | jaw 3], got (T, {d})"
            )));
        }
        if self.n_expr < EXPR_DIM {
            return Err(input(format!(
                "the model has {} expression components, sequences need {EXPR_DIM}",
                self.n_expr
            )));
        }
        if self.n_joints <= JAW_JOINT {
            return Err(input(format!(
                "the model has {} joints, no jaw joint",
                self.n_joints
            )));
        }
        if s > self.n_shape {
            return Err(input(format!(
                "shape has {s} components, the model {}",
                self.n_shape
            )));
        }
        Ok(())
    }

    /// Shape, expression and full pose for a `(T, 103)` sequence.
    fn sequence_inputs(
        &self,
        params: Tensor<2>,
        shape: Tensor<1>,
    ) -> Result<(Tensor<2>, Tensor<2>, Tensor<2>), FlameError> {
        let [t, d] = params.dims();
        let [s] = shape.dims();
        self.check_sequence(d, s)?;
        let mut shape = shape;
        if s < self.n_shape {
            shape = Tensor::cat(
                vec![shape, Tensor::zeros([self.n_shape - s], &self.device)],
                0,
            );
        }
        let shape = shape.reshape([1, self.n_shape]).repeat_dim(0, t);
        let mut expr = params.clone().slice([0..t, 0..EXPR_DIM]);
        if self.n_expr > EXPR_DIM {
            expr = Tensor::cat(
                vec![
                    expr,
                    Tensor::zeros([t, self.n_expr - EXPR_DIM], &self.device),
                ],
                1,
            );
        }
        let jaw = params.slice([0..t, EXPR_DIM..FRAME_DIM]);
        let mut parts = Vec::new();
        if JAW_JOINT > 0 {
            parts.push(Tensor::zeros([t, 3 * JAW_JOINT], &self.device));
        }
        parts.push(jaw);
        let rest = self.n_joints - JAW_JOINT - 1;
        if rest > 0 {
            parts.push(Tensor::zeros([t, 3 * rest], &self.device));
        }
        let pose = Tensor::cat(parts, 1);
        Ok((shape, expr, pose))
    }

    /// Decodes a face-parameter sequence `(T, 103)` = `[expression 100 | jaw 3]` with one fixed
    /// shape `(S ≤ n_shape)` and zero global, neck and eye pose → vertices `(T, V, 3)`.
    pub fn decode_sequence(
        &self,
        params: Tensor<2>,
        shape: Tensor<1>,
    ) -> Result<Tensor<3>, FlameError> {
        let (s, e, p) = self.sequence_inputs(params, shape)?;
        Ok(self.forward(s, e, p))
    }

    /// Convenience over host slices: `params` is `T × 103` row-major; returns `T × V × 3`.
    pub fn decode_sequence_host(
        &self,
        params: &[f32],
        shape: &[f32],
    ) -> Result<Vec<f32>, FlameError> {
        if !params.len().is_multiple_of(FRAME_DIM) {
            return Err(FlameError::Input {
                what: "face parameters".into(),
                reason: format!("{} values is not a multiple of {FRAME_DIM}", params.len()),
            });
        }
        check_magnitudes("face parameters", params, FRAME_DIM)?;
        check_magnitudes("shape", shape, shape.len().max(1))?;
        if let Some(fast) = &self.jaw_only {
            self.check_sequence(FRAME_DIM, shape.len())?;
            if let Some(i) = shape.iter().position(|x| !x.is_finite()) {
                return Err(FlameError::Input {
                    what: "shape".into(),
                    reason: format!("non-finite value at element {i}"),
                });
            }
            let mut full = shape.to_vec();
            full.resize(self.n_shape, 0.0);
            return Ok(self.decode_jaw_only(fast, params, &full));
        }
        let t = params.len() / FRAME_DIM;
        let p = tensor2(params.to_vec(), [t, FRAME_DIM], &self.device);
        let s =
            Tensor::<1>::from_data(TensorData::new(shape.to_vec(), [shape.len()]), &self.device);
        let (s, e, p) = self.sequence_inputs(p, s)?;
        // Transposing (T, 3, V) → (T, V, 3) is much cheaper on the host than as a tensor op.
        let cm = to_vec(self.forward_coord_major(s, e, p).0);
        let v = self.n_verts;
        let mut out = vec![0.0f32; cm.len()];
        for (frame, src) in out.chunks_exact_mut(3 * v).zip(cm.chunks_exact(3 * v)) {
            for c in 0..3 {
                for (vi, &x) in src[c * v..(c + 1) * v].iter().enumerate() {
                    frame[vi * 3 + c] = x;
                }
            }
        }
        Ok(out)
    }

    /// The generic path of [`Self::decode_sequence_host`] (full LBS over every joint), for
    /// checking the sequence path against.
    pub fn decode_sequence_host_generic(
        &self,
        params: &[f32],
        shape: &[f32],
    ) -> Result<Vec<f32>, FlameError> {
        let t = params.len() / FRAME_DIM;
        let p = tensor2(params.to_vec(), [t, FRAME_DIM], &self.device);
        let s =
            Tensor::<1>::from_data(TensorData::new(shape.to_vec(), [shape.len()]), &self.device);
        let (s, e, p) = self.sequence_inputs(p, s)?;
        let verts = to_vec(self.forward(s, e, p));
        Ok(verts)
    }

    /// `(T, 103)` checked parameters and the full shape `(n_shape,)` → `(T, V, 3)`.
    fn decode_jaw_only(&self, fast: &JawOnly, params: &[f32], shape: &[f32]) -> Vec<f32> {
        let t = params.len() / FRAME_DIM;
        let v = self.n_verts;
        let ns = self.n_shape;
        // The shaped head, once per call: template + shape · shapedirs (zero components skipped).
        let mut base = fast.template.clone();
        for (ki, &b) in shape.iter().enumerate() {
            if b != 0.0 {
                let row = &fast.shapedirs[ki * 3 * v..(ki + 1) * 3 * v];
                for (x, &d) in base.iter_mut().zip(row) {
                    *x += b * d;
                }
            }
        }
        // Per frame: the jaw rotation (FLAME's Rodrigues), the expression, R − I.
        let mut x = vec![0.0f32; t * (EXPR_DIM + 9)];
        let mut rot = vec![[0.0f32; 9]; t];
        for f in 0..t {
            let frame = &params[f * FRAME_DIM..(f + 1) * FRAME_DIM];
            let r = rodrigues_host([frame[EXPR_DIM], frame[EXPR_DIM + 1], frame[EXPR_DIM + 2]]);
            let row = &mut x[f * (EXPR_DIM + 9)..(f + 1) * (EXPR_DIM + 9)];
            row[..EXPR_DIM].copy_from_slice(&frame[..EXPR_DIM]);
            for (i, out) in row[EXPR_DIM..].iter_mut().enumerate() {
                *out = r[i] - if i % 4 == 0 { 1.0 } else { 0.0 };
            }
            rot[f] = r;
        }
        // The jaw's rest position per frame (the joint regressor is linear in the betas).
        let mut jaw_base = fast.jaw_template;
        for (ki, &b) in shape.iter().enumerate() {
            for c in 0..3 {
                jaw_base[c] += b * fast.jaw_dirs[ki * 3 + c];
            }
        }
        let mut out = vec![0.0f32; t * v * 3];
        let inputs = BlendInputs {
            fast,
            params,
            rot: &rot,
            x: &x,
            base: &base,
            jaw_base,
            t,
            v,
            ns,
        };
        // Blocks of vertices in parallel: each block's `(T, 109) · (109, 3·block)` product
        // (three gemm calls, one per coordinate) lands in a buffer that stays in cache for the
        // blend, instead of one 15 MB product written to memory and read back.
        let blocks = v.div_ceil(VERTEX_BLOCK);
        let shared = SharedOut(out.as_mut_ptr());
        (0..blocks).into_par_iter().for_each(|b| {
            blend_block(
                &inputs,
                b * VERTEX_BLOCK,
                ((b + 1) * VERTEX_BLOCK).min(v),
                &shared,
            )
        });
        out
    }
}

/// Vertices per task of [`FlameLayer::decode_jaw_only`]: `3 × T × 256` floats of product
/// (768 KB at 256 frames) stay in the L2 cache.
const VERTEX_BLOCK: usize = 256;

/// The `(T, V, 3)` output, written by blocks of vertices from several threads.
struct SharedOut(*mut f32);
// SAFETY: every task writes only its own vertices' entries (`blend_block`'s `v0..v1` of each
// frame), so no two threads write the same element, and nothing reads `out` until they end.
unsafe impl Sync for SharedOut {}

/// Vertices `v0..v1` of every frame: their blendshape offsets by gemm, then the jaw blend.
fn blend_block(a: &BlendInputs, v0: usize, v1: usize, out: &SharedOut) {
    let (t, v, nb) = (a.t, a.v, v1 - v0);
    let k = EXPR_DIM + 9;
    // offsets[c][f][i]: coordinate c of vertex v0 + i in frame f.
    let mut offsets = vec![0.0f32; 3 * t * nb];
    for c in 0..3 {
        // SAFETY: the destination is t × nb row-major inside `offsets` (row stride nb), `x` is
        // t × 109 row-major and the columns c·V + v0 .. c·V + v1 of `dirs` (109 × 3V row-major,
        // row stride 3V) are in bounds; nothing aliases the destination.
        unsafe {
            gemm::gemm(
                t,
                nb,
                k,
                offsets[c * t * nb..].as_mut_ptr(),
                1,
                nb as isize,
                false,
                a.x.as_ptr(),
                1,
                k as isize,
                a.fast.dirs[c * v + v0..].as_ptr(),
                1,
                (3 * v) as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    }
    for f in 0..t {
        // SAFETY: frame f's vertices v0..v1 are `out[(f·V + v0)·3 .. (f·V + v1)·3]`, in bounds
        // of the (T, V, 3) buffer and written by this task only (see `SharedOut`).
        let dst = unsafe { std::slice::from_raw_parts_mut(out.0.add((f * v + v0) * 3), nb * 3) };
        let off = |c: usize| &offsets[(c * t + f) * nb..(c * t + f + 1) * nb];
        blend_frame(a, f, v0, [off(0), off(1), off(2)], dst);
    }
}

/// What the jaw blend reads (see [`FlameLayer::decode_jaw_only`]).
struct BlendInputs<'a> {
    fast: &'a JawOnly,
    params: &'a [f32],
    rot: &'a [[f32; 9]],
    /// `(T, 109)`: each frame's expression and `R − I`, the gemm's left side.
    x: &'a [f32],
    base: &'a [f32],
    jaw_base: [f32; 3],
    t: usize,
    v: usize,
    ns: usize,
}

/// The jaw blend of frame `f` into `dst` (`(V, 3)`): compiled for AVX-512 / AVX2 where the
/// CPU has them (chosen at run time, so the default build stays portable; same operations in
/// the same order, so every path gives the same bits).
fn blend_frame(a: &BlendInputs, f: usize, v0: usize, off: [&[f32]; 3], dst: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn v4(a: &BlendInputs, f: usize, v0: usize, off: [&[f32]; 3], dst: &mut [f32]) {
            blend_frame_body(a, f, v0, off, dst)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn v3(a: &BlendInputs, f: usize, v0: usize, off: [&[f32]; 3], dst: &mut [f32]) {
            blend_frame_body(a, f, v0, off, dst)
        }
        match formats::cpu::level() {
            // SAFETY: `level` never exceeds what the CPU has: AVX-512F, AVX2 and FMA here.
            formats::cpu::Level::Avx512 => return unsafe { v4(a, f, v0, off, dst) },
            // SAFETY: as above: AVX2 and FMA.
            formats::cpu::Level::Avx2 => return unsafe { v3(a, f, v0, off, dst) },
            formats::cpu::Level::Portable => {}
        }
    }
    blend_frame_body(a, f, v0, off, dst)
}

#[inline(always)]
fn blend_frame_body(a: &BlendInputs, f: usize, v0: usize, off: [&[f32]; 3], dst: &mut [f32]) {
    let (fast, params, rot, base, jaw_base, v, ns) =
        (a.fast, a.params, a.rot, a.base, a.jaw_base, a.v, a.ns);
    let frame = &params[f * FRAME_DIM..(f + 1) * FRAME_DIM];
    let mut j = jaw_base;
    for (e, &b) in frame[..EXPR_DIM].iter().enumerate() {
        for c in 0..3 {
            j[c] += b * fast.jaw_dirs[(ns + e) * 3 + c];
        }
    }
    let r = &rot[f];
    // Relative transform [R | j − R j]; skinned: s_v · p + w_v · ((R − I) p + t).
    let tr = [
        j[0] - (r[0] * j[0] + r[1] * j[1] + r[2] * j[2]),
        j[1] - (r[3] * j[0] + r[4] * j[1] + r[5] * j[2]),
        j[2] - (r[6] * j[0] + r[7] * j[1] + r[8] * j[2]),
    ];
    for (i, d) in dst.chunks_exact_mut(3).enumerate() {
        let vi = v0 + i;
        let p = [
            base[vi] + off[0][i],
            base[v + vi] + off[1][i],
            base[2 * v + vi] + off[2][i],
        ];
        let (s, w) = (fast.weight_sum[vi], fast.jaw_weight[vi]);
        for c in 0..3 {
            let rp = r[c * 3] * p[0] + r[c * 3 + 1] * p[1] + r[c * 3 + 2] * p[2];
            d[c] = s * p[c] + w * (rp - p[c] + tr[c]);
        }
    }
}

/// [`rodrigues`] for one axis-angle vector on the host, row-major `3 × 3`, with FLAME's
/// `θ = ‖r + 1e-8‖`.
fn rodrigues_host(r: [f32; 3]) -> [f32; 9] {
    let angle = ((r[0] + 1e-8).powi(2) + (r[1] + 1e-8).powi(2) + (r[2] + 1e-8).powi(2)).sqrt();
    let [x, y, z] = [r[0] / angle, r[1] / angle, r[2] / angle];
    let k = [0.0, -z, y, z, 0.0, -x, -y, x, 0.0];
    let (sin, cos) = (angle.sin(), angle.cos());
    let mut out = [0.0f32; 9];
    for i in 0..3 {
        for jj in 0..3 {
            let kk: f32 = (0..3).map(|m| k[i * 3 + m] * k[m * 3 + jj]).sum();
            let eye = if i == jj { 1.0 } else { 0.0 };
            out[i * 3 + jj] = eye + k[i * 3 + jj] * sin + kk * (1.0 - cos);
        }
    }
    out
}

/// Reads a tensor back to the host as f32.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 tensor data")
}

/// Axis-angle (N, 3) → rotation matrices (N, 3, 3), exactly as FLAME's reference `lbs.py`:
/// `θ = ‖r + 1e-8‖`, `R = I + sin θ K + (1 − cos θ) K²` with `K` the skew matrix of `r / θ`.
pub fn rodrigues(rot_vecs: Tensor<2>) -> Tensor<3> {
    let [n, _] = rot_vecs.dims();
    let device = rot_vecs.device();
    let angle = (rot_vecs.clone() + 1e-8).square().sum_dim(1).sqrt(); // (N, 1)
    let dir = rot_vecs / angle.clone();
    let rx = dir.clone().slice([0..n, 0..1]);
    let ry = dir.clone().slice([0..n, 1..2]);
    let rz = dir.slice([0..n, 2..3]);
    let zeros = Tensor::<2>::zeros([n, 1], &device);
    let k = Tensor::cat(
        vec![
            zeros.clone(),
            -rz.clone(),
            ry.clone(),
            rz,
            zeros.clone(),
            -rx.clone(),
            -ry,
            rx,
            zeros,
        ],
        1,
    )
    .reshape([n, 3, 3]);
    let sin = angle.clone().sin().reshape([n, 1, 1]);
    let cos = angle.cos().reshape([n, 1, 1]);
    let eye: Tensor<2> = Tensor::eye(3, &device);
    let eye = eye.unsqueeze::<3>();
    eye + k.clone() * sin + k.clone().matmul(k) * (-cos + 1.0)
}

/// Largest |coefficient| the host decoders take. FLAME's coefficients lie within a few units
/// (expression and shape in standard deviations, the jaw in radians); far beyond this the
/// blend sums overflow f32 and the vertices come out NaN or infinite (1e30 did, silently).
pub const MAX_COEFFICIENT: f32 = 1.0e4;

/// Refuses non-finite values and values beyond ±[`MAX_COEFFICIENT`], naming the row and
/// column of `values` seen as rows of `width`.
fn check_magnitudes(what: &str, values: &[f32], width: usize) -> Result<(), FlameError> {
    match values
        .iter()
        .position(|x| !(x.is_finite() && x.abs() <= MAX_COEFFICIENT))
    {
        None => Ok(()),
        Some(i) => Err(FlameError::Input {
            what: what.into(),
            reason: format!(
                "{} at row {}, column {}: FLAME coefficients must be finite and within \
                 ±{MAX_COEFFICIENT:e}",
                values[i],
                i / width,
                i % width
            ),
        }),
    }
}
