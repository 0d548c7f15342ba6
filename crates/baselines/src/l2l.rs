//! The pieces CodeTalker's stage 1 and both ProbTalk3D stages are built from, written once:
//! the "learning2listen" pre-LN transformer block of BASELINES.md §0.4 ([`Block`], [`Stack`]),
//! the convolutional front that precedes every stack ([`Front`]: replicate-padded Conv1d k 5 →
//! LeakyReLU(0.2) → InstanceNorm over time → Linear → positional encoding) and the sinusoid.

use crate::check;
use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{
    Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig1d,
};
use burn::tensor::activation::{leaky_relu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// GELU in its tanh form, `0.5x(1 + tanh(√(2/π)(x + 0.044715x³)))` (§0.4: the reference's).
pub fn gelu_tanh(x: Tensor<3>) -> Tensor<3> {
    let c = (2.0 / std::f64::consts::PI).sqrt();
    let inner = (x.clone() + x.clone().powi_scalar(3) * 0.044715) * c;
    x * (inner.tanh() + 1.0) * 0.5
}

/// Self-attention of §0.4: one bias-free Linear to Q, K, V, logits scaled by the **full**
/// width's `hidden^−0.5` (not the head width's; trained weights depend on it), no mask.
#[derive(Module, Debug)]
pub struct Attention {
    pub qkv: Linear,
    pub proj: Linear,
    pub heads: usize,
}

impl Attention {
    /// `(B, T, d)` → `(B, T, d)`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let (h, dh) = (self.heads, d / self.heads);
        let qkv = self.qkv.forward(x);
        let part = |i: usize| {
            qkv.clone()
                .narrow(2, i * d, d)
                .reshape([b, t, h, dh])
                .swap_dims(1, 2)
        };
        let (q, k, v) = (part(0), part(1), part(2));
        let w = softmax(q.matmul(k.swap_dims(2, 3)) / (d as f64).sqrt(), 3);
        self.proj
            .forward(w.matmul(v).swap_dims(1, 2).reshape([b, t, d]))
    }
}

/// `x += Attn(LN(x)); x += MLP(LN(x))`, LN eps 1e-5, tanh-GELU MLP, no dropout.
#[derive(Module, Debug)]
pub struct Block {
    pub norm1: LayerNorm,
    pub attn: Attention,
    pub norm2: LayerNorm,
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Block {
    pub fn new(d: usize, heads: usize, ff: usize, device: &Device) -> Self {
        Self {
            norm1: LayerNormConfig::new(d).init(device),
            attn: Attention {
                qkv: LinearConfig::new(d, 3 * d).with_bias(false).init(device),
                proj: LinearConfig::new(d, d).init(device),
                heads,
            },
            norm2: LayerNormConfig::new(d).init(device),
            fc1: LinearConfig::new(d, ff).init(device),
            fc2: LinearConfig::new(ff, d).init(device),
        }
    }

    /// `(B, T, d)` → `(B, T, d)`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.attn.forward(self.norm1.forward(x));
        let y = self
            .fc2
            .forward(gelu_tanh(self.fc1.forward(self.norm2.forward(x.clone()))));
        x + y
    }
}

/// Sizes of one stack of §0.4 blocks and its [`Front`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    pub hidden: usize,
    pub heads: usize,
    pub ff: usize,
    pub layers: usize,
    pub position: Position,
    pub dropout: f64,
}

impl StackConfig {
    pub fn validate(&self) -> Result<(), String> {
        check::heads("hidden", self.hidden, self.heads)?;
        check::positive(&[("ff", self.ff)])?;
        check::dropout("dropout", self.dropout)
    }

    pub fn init_front(&self, device: &Device) -> Front {
        let d = self.hidden;
        Front {
            conv: Conv1dConfig::new(d, d, 5)
                .with_padding(PaddingConfig1d::Valid)
                .init(device),
            linear: LinearConfig::new(d, d).init(device),
            dropout: DropoutConfig::new(self.dropout).init(),
            position: self.position,
        }
    }

    pub fn init_stack(&self, device: &Device) -> Stack {
        Stack {
            blocks: (0..self.layers)
                .map(|_| Block::new(self.hidden, self.heads, self.ff, device))
                .collect(),
        }
    }
}

/// Which positional encoding a [`Front`] adds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Position {
    /// The sinusoid of each frame's index (ProbTalk3D, correctly batch-first).
    Sinusoid,
    /// CodeTalker's fault 1 (BASELINES §2.7) reproduced: the table is indexed by the batch,
    /// so with batch 1 every frame gets the position-0 vector (0 on even, 1 on odd dims).
    Constant,
}

/// Sinusoidal positional encoding `(t, d)` row-major, base 10000, sin on even dims.
pub fn sinusoid(t: usize, d: usize) -> Vec<f32> {
    (0..t)
        .flat_map(|pos| crate::periodic::ppe_row(pos, d, usize::MAX))
        .collect()
}

/// Replicate-padded Conv1d (k 5) → LeakyReLU(0.2) → InstanceNorm over time (no affine, eps
/// 1e-5) → Linear → positional encoding → dropout: what precedes each §0.4 stack in
/// CodeTalker and ProbTalk3D.
#[derive(Module, Debug)]
pub struct Front {
    pub conv: Conv1d,
    pub linear: Linear,
    pub dropout: Dropout,
    #[module(skip)]
    pub position: Position,
}

/// `(B, T, C)` padded by repeating the first and last frame twice (replicate, pad 2).
fn replicate_pad(x: Tensor<3>) -> Tensor<3> {
    let t = x.dims()[1];
    let first = x.clone().narrow(1, 0, 1);
    let last = x.clone().narrow(1, t - 1, 1);
    Tensor::cat(vec![first.clone(), first, x, last.clone(), last], 1)
}

/// Normalises each channel of `(B, T, C)` over time (biased variance, eps 1e-5).
pub fn instance_norm(x: Tensor<3>) -> Tensor<3> {
    let mean = x.clone().mean_dim(1);
    let centred = x - mean;
    let var = centred.clone().powi_scalar(2).mean_dim(1);
    centred / (var + 1e-5).sqrt()
}

impl Front {
    /// `(B, T, d)` → `(B, T, d)`; `T ≥ 1`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, t, d] = x.dims();
        let y = self
            .conv
            .forward(replicate_pad(x).swap_dims(1, 2))
            .swap_dims(1, 2);
        let y = instance_norm(leaky_relu(y, 0.2));
        let y = self.linear.forward(y);
        let device = y.device();
        let pe = match self.position {
            Position::Sinusoid => {
                Tensor::<2>::from_data(TensorData::new(sinusoid(t, d), [t, d]), &device)
                    .unsqueeze::<3>()
            }
            Position::Constant => {
                Tensor::<2>::from_data(TensorData::new(sinusoid(1, d), [1, d]), &device)
                    .unsqueeze::<3>()
            }
        };
        self.dropout.forward(y + pe)
    }
}

/// A stack of §0.4 blocks (no final LayerNorm).
#[derive(Module, Debug)]
pub struct Stack {
    pub blocks: Vec<Block>,
}

impl Stack {
    /// `(B, T, d)` → `(B, T, d)`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.blocks.iter().fold(x, |x, b| b.forward(x))
    }
}
