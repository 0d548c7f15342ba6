//! The host attention kernels of [`crate::attention`] as one differentiable burn operation on
//! flex: a custom autodiff node (burn's backend-extension `Backward` mechanism) whose backward
//! pass is [`attention::backward`], so training never builds the `(B, H, T, T)` score, softmax
//! and dropout-mask tensors that burn's decomposed attention stores.
//!
//! On any other backend (wgpu) [`self_attention`] returns `None` and the caller keeps burn's
//! own layer.

use burn::backend::Flex;
use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::tensor::{Distribution, Tensor, TensorData};

use crate::attention::{self, Dims, Dropout};

type Ad = Autodiff<Flex>;

/// What the backward pass needs: the inputs on the host, the context and the row log-sum-exps.
#[derive(Debug, Clone)]
struct State {
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    out: Vec<f32>,
    lse: Vec<f32>,
    dims: Dims,
    lengths: Vec<usize>,
    drop: Dropout,
}

#[derive(Debug)]
struct FusedAttentionBackward;

impl Backward<Flex, 3> for FusedAttentionBackward {
    type State = State;

    fn backward(self, ops: Ops<State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let s = ops.state;
        let dout = flex_host(&grads.consume::<Flex>(&ops.node));
        let saved = attention::Saved {
            q: &s.q,
            k: &s.k,
            v: &s.v,
            out: &s.out,
            lse: &s.lse,
        };
        let (dq, dk, dv) = attention::backward(saved, &dout, s.dims, &s.lengths, s.drop);
        let [b, t, h, dkw] = s.dims;
        for (node, g) in ops.parents.into_iter().zip([dq, dk, dv]) {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, flex_tensor(g, [b, t, h * dkw]));
            }
        }
    }
}

fn flex_host(t: &FlexTensor) -> Vec<f32> {
    let c = t.to_contiguous();
    match c.as_slice::<f32>() {
        Some(s) => s.to_vec(),
        // Another float type (never in this crate's models): convert through burn.
        None => crate::host(Tensor::<3>::from_primitive::<Flex>(c)),
    }
}

/// Runs `f` on the values of a float tensor on flex (with or without autodiff) without
/// copying them when they are contiguous f32 already; `None` off flex.
pub fn with_host_values<const D: usize, R>(
    t: &Tensor<D>,
    f: impl FnOnce(&[f32]) -> R,
) -> Option<R> {
    let flex = if t.is_autodiff() {
        t.clone()
            .detach()
            .try_into_primitive::<Ad>()
            .ok()?
            .into_primitive()
    } else {
        t.clone().try_into_primitive::<Flex>().ok()?
    };
    let flex = flex.to_contiguous();
    match flex.as_slice::<f32>() {
        Some(values) => Some(f(values)),
        None => Some(f(&flex_host(&flex))),
    }
}

fn flex_tensor(x: Vec<f32>, shape: [usize; 3]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(x, shape))
}

/// A dropout seed drawn from burn's RNG on `device`, so `device.seed(s)` makes training
/// reproducible exactly as it does for burn's own dropout.
fn draw_seed(device: &burn::tensor::Device) -> u64 {
    let u = crate::host(Tensor::<1>::random(
        [2],
        Distribution::Uniform(0.0, 1.0),
        device,
    ));
    let part = |x: f32| ((x as f64) * 4_294_967_296.0) as u64 & 0xFFFF_FFFF;
    part(u[0]) | (part(u[1]) << 32)
}

/// The attention dropout of a training pass: probability `p` under a seed drawn from burn's
/// RNG when `q` is on an autodiff device (as burn's `Dropout`), none otherwise.
pub fn training_dropout(p: f64, q: &Tensor<3>) -> Dropout {
    if p > 0.0 && q.is_autodiff() {
        Dropout {
            p: p as f32,
            seed: draw_seed(&q.device()),
        }
    } else {
        Dropout::NONE
    }
}

/// Multi-head self-attention context `(B, T, H·dk)` of the projected `q, k, v` (each
/// `(B, T, H·dk)`), keys `≥ lengths[b]` masked, attention weights dropped as `drop` says
/// (see [`training_dropout`]). `None` when the tensors are not on flex (the caller then uses
/// burn's decomposed attention).
pub fn self_attention(
    q: &Tensor<3>,
    k: &Tensor<3>,
    v: &Tensor<3>,
    heads: usize,
    lengths: &[usize],
    drop: Dropout,
) -> Option<Tensor<3>> {
    let [b, t, d] = q.dims();
    if heads == 0 || d % heads != 0 {
        return None;
    }
    let dims = [b, t, heads, d / heads];
    if !q.is_autodiff() {
        let qp = q.clone().try_into_primitive::<Flex>().ok()?;
        let kp = k.clone().try_into_primitive::<Flex>().ok()?;
        let vp = v.clone().try_into_primitive::<Flex>().ok()?;
        let (qh, kh, vh) = (flex_host(&qp), flex_host(&kp), flex_host(&vp));
        let ctx = attention::forward(&qh, &kh, &vh, dims, lengths, drop).0;
        return Some(Tensor::from_primitive::<Flex>(flex_tensor(ctx, [b, t, d])));
    }
    let qa = q.clone().try_into_primitive::<Ad>().ok()?;
    let ka = k.clone().try_into_primitive::<Ad>().ok()?;
    let va = v.clone().try_into_primitive::<Ad>().ok()?;
    let (qh, kh, vh) = (
        flex_host(qa.primitive()),
        flex_host(ka.primitive()),
        flex_host(va.primitive()),
    );
    let (out, lse) = attention::forward(&qh, &kh, &vh, dims, lengths, drop);
    let out_t = flex_tensor(out.clone(), [b, t, d]);
    let result = match FusedAttentionBackward
        .prepare::<NoCheckpointing>([qa.node(), ka.node(), va.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish(
            State {
                q: qh,
                k: kh,
                v: vh,
                out,
                lse,
                dims,
                lengths: lengths.to_vec(),
                drop,
            },
            out_t,
        ),
        OpsKind::UnTracked(prep) => prep.finish(out_t),
    };
    Some(Tensor::from_primitive::<Ad>(result))
}
