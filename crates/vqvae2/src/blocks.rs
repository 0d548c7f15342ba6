//! Building blocks: masks per time resolution, padding, masked instance norm, down and up blocks,
//! sinusoidal positions, and the `S ⊙ T ⊙ (…)` fusion.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv1d, Conv1dConfig, ConvTranspose1d, ConvTranspose1dConfig};
use burn::nn::pool::{MaxPool1d, MaxPool1dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Bool, Device, Tensor, TensorData};

/// Which frames are valid at one time resolution. Sequences are valid from frame 0 to
/// `len − 1`; the rest is padding.
#[derive(Debug, Clone)]
pub struct Mask {
    /// Valid lengths per batch item.
    pub lengths: Vec<usize>,
    /// `(B, 1, T)`: 1 on valid frames.
    pub valid: Tensor<3>,
    /// `(B, 1, T)`: 1 on each item's last valid frame.
    pub last: Tensor<3>,
    /// `(B, T)`: true on padding (burn's key-padding convention).
    pub pad: Tensor<2, Bool>,
    pub t: usize,
}

impl Mask {
    pub fn new(lengths: &[usize], t: usize, device: &Device) -> Self {
        let b = lengths.len();
        let mut valid = vec![0.0f32; b * t];
        let mut last = vec![0.0f32; b * t];
        let mut pad = vec![true; b * t];
        for (i, &l) in lengths.iter().enumerate() {
            let l = l.clamp(1, t);
            for f in 0..l {
                valid[i * t + f] = 1.0;
                pad[i * t + f] = false;
            }
            last[i * t + l - 1] = 1.0;
        }
        Self {
            lengths: lengths.to_vec(),
            valid: Tensor::from_data(TensorData::new(valid, [b, 1, t]), device),
            last: Tensor::from_data(TensorData::new(last, [b, 1, t]), device),
            pad: Tensor::from_data(TensorData::new(pad, [b, t]), device),
            t,
        }
    }

    /// The mask at half the time resolution (a frame is valid if either of its two is).
    pub fn halve(&self, device: &Device) -> Self {
        let lengths: Vec<usize> = self.lengths.iter().map(|&l| l.div_ceil(2)).collect();
        Self::new(&lengths, self.t / 2, device)
    }

    /// `(B, C, T)`: padding frames replaced by the item's last valid frame, so that a
    /// replicate-padded convolution or a pool sees the sequence as if it ended there.
    pub fn fill_padding(&self, x: Tensor<3>) -> Tensor<3> {
        let last = (x.clone() * self.last.clone()).sum_dim(2); // (B, C, 1)
        x * self.valid.clone() + last * (-self.valid.clone() + 1.0)
    }

    /// Time-major `(B, T, 1)` copy of the valid mask.
    pub fn valid_time_major(&self) -> Tensor<3> {
        self.valid.clone().swap_dims(1, 2)
    }
}

/// Masks at the five resolutions the model uses: T, T/2, T/4, T/8 (`z_bottom`'s) and T/16
/// (`z_top`'s), the padded length a multiple of 16.
#[derive(Debug, Clone)]
pub struct Masks {
    levels: [Mask; 5],
}

impl Masks {
    pub fn new(lengths: &[usize], t_padded: usize, device: &Device) -> Self {
        let t = Mask::new(lengths, t_padded, device);
        let t2 = t.halve(device);
        let t4 = t2.halve(device);
        let t8 = t4.halve(device);
        let t16 = t8.halve(device);
        Self {
            levels: [t, t2, t4, t8, t16],
        }
    }

    /// The mask at T / 2^`halvings` (0 to 4).
    pub fn level(&self, halvings: usize) -> &Mask {
        &self.levels[halvings]
    }

    /// The face frames' mask (T).
    pub fn frames(&self) -> &Mask {
        &self.levels[0]
    }

    /// The bottom level's mask (T/8, `z_bottom`).
    pub fn bottom(&self) -> &Mask {
        &self.levels[3]
    }

    /// The top level's mask (T/16, `z_top`).
    pub fn top(&self) -> &Mask {
        &self.levels[4]
    }
}

/// Pads `(B, T, C)` along time to `t_padded` with zeros.
pub fn pad_time(x: Tensor<3>, t_padded: usize) -> Tensor<3> {
    let [b, t, c] = x.dims();
    if t == t_padded {
        return x;
    }
    Tensor::cat(
        vec![x.clone(), Tensor::zeros([b, t_padded - t, c], &x.device())],
        1,
    )
}

/// `(B, T, C)` ↔ `(B, C, T)`.
pub fn to_channels(x: Tensor<3>) -> Tensor<3> {
    x.swap_dims(1, 2)
}

/// What the down and up blocks' norm takes its statistics over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormOver {
    /// Each channel over the window's valid frames: InstanceNorm1d, the paper's. A window
    /// whose input hardly changes (a long silence) is normalised to full scale, and its mean
    /// is removed: such a window decodes to the average face, moving.
    #[default]
    Time,
    /// Each frame over its channels (a layer norm per frame, with the same per-channel `γ, β`):
    /// no frame's value depends on the rest of the window. Not in the reference.
    Frame,
}

/// InstanceNorm1d with affine parameters whose statistics come from valid frames only (or,
/// with [`NormOver::Frame`], each frame's own statistics over its channels).
#[derive(Module, Debug)]
pub struct MaskedInstanceNorm {
    pub gamma: Param<Tensor<1>>,
    pub beta: Param<Tensor<1>>,
    pub eps: f64,
    #[module(skip)]
    pub over: NormOver,
}

impl MaskedInstanceNorm {
    pub fn new(channels: usize, device: &Device) -> Self {
        Self {
            gamma: Param::from_tensor(Tensor::ones([channels], device)),
            beta: Param::from_tensor(Tensor::zeros([channels], device)),
            eps: 1e-5,
            over: NormOver::Time,
        }
    }

    /// (B, C, T) → (B, C, T)
    pub fn forward(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        let [_, c, _] = x.dims();
        if self.over == NormOver::Frame {
            let mean = x.clone().mean_dim(1); // (B, 1, T)
            let centred = x - mean;
            let var = centred.clone().square().mean_dim(1);
            let y = centred / (var + self.eps).sqrt();
            return y * self.gamma.val().reshape([1, c, 1]) + self.beta.val().reshape([1, c, 1]);
        }
        let m = mask.valid.clone();
        let count = m.clone().sum_dim(2).clamp_min(1.0); // (B, 1, 1)
        let mean = (x.clone() * m.clone()).sum_dim(2) / count.clone();
        let centred = x - mean;
        let var = (centred.clone().square() * m).sum_dim(2) / count;
        let y = centred / (var + self.eps).sqrt();
        y * self.gamma.val().reshape([1, c, 1]) + self.beta.val().reshape([1, c, 1])
    }
}

fn leaky_relu(x: Tensor<3>) -> Tensor<3> {
    x.clone().clamp_min(0.0) + x.clamp_max(0.0) * 0.2
}

/// `Conv1d(k=3, pad=1, replicate) → InstanceNorm1d(affine) → LeakyReLU(0.2) → MaxPool1d(2)`.
#[derive(Module, Debug)]
pub struct DownBlock {
    pub conv: Conv1d,
    pub norm: MaskedInstanceNorm,
    pub pool: MaxPool1d,
}

impl DownBlock {
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            conv: Conv1dConfig::new(c_in, c_out, 3).init(device),
            norm: MaskedInstanceNorm::new(c_out, device),
            pool: MaxPool1dConfig::new(2).with_stride(2).init(),
        }
    }

    /// (B, C_in, T) at `mask` → (B, C_out, T/2). At inference on flex, one host pass
    /// ([`crate::inference::down_block`]); elsewhere burn's operations.
    pub fn forward(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        if let Some(y) = crate::inference::down_block(self, x.clone(), mask) {
            return y;
        }
        self.forward_reference(x, mask)
    }

    /// burn's operations, always (training, and the reference of the host pass).
    pub fn forward_reference(&self, x: Tensor<3>, mask: &Mask) -> Tensor<3> {
        let x = self.conv.forward(replicate_pad(mask.fill_padding(x)));
        let x = leaky_relu(self.norm.forward(x, mask));
        self.pool.forward(mask.fill_padding(x))
    }
}

/// Pads one frame on each side with copies of the edge frames (PyTorch's `padding_mode="replicate"`).
pub fn replicate_pad(x: Tensor<3>) -> Tensor<3> {
    let [b, c, t] = x.dims();
    let first = x.clone().slice([0..b, 0..c, 0..1]);
    let last = x.clone().slice([0..b, 0..c, t - 1..t]);
    Tensor::cat(vec![first, x, last], 2)
}

/// `ConvTranspose1d(k=3, stride=2, pad=1, output_padding=1) → InstanceNorm1d(affine) → LeakyReLU(0.2)`: exact ×2.
#[derive(Module, Debug)]
pub struct UpBlock {
    pub conv: ConvTranspose1d,
    pub norm: MaskedInstanceNorm,
}

impl UpBlock {
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            conv: ConvTranspose1dConfig::new([c_in, c_out], 3)
                .with_stride(2)
                .with_padding(1)
                .with_padding_out(1)
                .init(device),
            norm: MaskedInstanceNorm::new(c_out, device),
        }
    }

    /// (B, C_in, T) at `mask_in` → (B, C_out, 2T) at `mask_out`. Padding is zeroed first, so
    /// valid frames see the sequence end exactly as an unpadded transposed convolution does.
    /// At inference on flex, one host pass ([`crate::inference::up_block`]).
    pub fn forward(&self, x: Tensor<3>, mask_in: &Mask, mask_out: &Mask) -> Tensor<3> {
        if let Some(y) = crate::inference::up_block(self, x.clone(), mask_in, mask_out) {
            return y;
        }
        self.forward_reference(x, mask_in, mask_out)
    }

    /// burn's operations, always (training, and the reference of the host pass).
    pub fn forward_reference(&self, x: Tensor<3>, mask_in: &Mask, mask_out: &Mask) -> Tensor<3> {
        let x = self.conv.forward(x * mask_in.valid.clone());
        leaky_relu(self.norm.forward(x, mask_out))
    }
}

/// Sinusoidal positions `(T, d)`: `pe[t, 2i] = sin(t / 10000^(2i/d))`, `pe[t, 2i+1] = cos(…)`.
/// Tables are computed once per `(T, d)` and kept (every transformer call of every forward
/// asks for one; computing it was about 1.5 % of a B = 1 generation, all of it serial).
pub fn sinusoids(t: usize, d: usize, device: &Device) -> Tensor<2> {
    type Tables = std::collections::HashMap<(usize, usize), std::sync::Arc<Vec<f32>>>;
    static TABLES: std::sync::OnceLock<std::sync::Mutex<Tables>> = std::sync::OnceLock::new();
    let table = {
        let mut tables = TABLES
            .get_or_init(Default::default)
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        // At most a few dozen lengths are ever asked for; a bound keeps a long-running server
        // from keeping every length it has seen.
        if tables.len() > 256 {
            tables.clear();
        }
        tables
            .entry((t, d))
            .or_insert_with(|| std::sync::Arc::new(sinusoid_table(t, d)))
            .clone()
    };
    Tensor::from_data(TensorData::new(table.to_vec(), [t, d]), device)
}

fn sinusoid_table(t: usize, d: usize) -> Vec<f32> {
    let mut pe = vec![0.0f32; t * d];
    for p in 0..t {
        for i in 0..d / 2 {
            let angle = p as f64 / 10000f64.powf(2.0 * i as f64 / d as f64);
            pe[p * d + 2 * i] = angle.sin() as f32;
            pe[p * d + 2 * i + 1] = angle.cos() as f32;
        }
    }
    pe
}

/// The text condition: one embedding per clip, broadcast over time (the paper), or one per
/// frame of the padded length (emotion that changes over time: keyed sentences interpolated).
/// `T = Linear(t)` is affine, so a level that runs at 1/k of the frame rate sees the mean of
/// its k frames' embeddings, i.e. the mean of their `T`.
#[derive(Clone, Debug)]
pub enum Text {
    /// `(B, text_dim)`.
    Clip(Tensor<2>),
    /// `(B, T_p, text_dim)`.
    Frames(Tensor<3>),
}

impl From<&Tensor<2>> for Text {
    fn from(t: &Tensor<2>) -> Self {
        Text::Clip(t.clone())
    }
}

impl From<&Text> for Text {
    fn from(t: &Text) -> Self {
        t.clone()
    }
}

impl Text {
    /// The same shape, all zeros: "no sentence" (text dropout and guidance).
    pub fn zeros_like(&self) -> Self {
        match self {
            Text::Clip(t) => Text::Clip(t.zeros_like()),
            Text::Frames(f) => Text::Frames(f.zeros_like()),
        }
    }

    /// The condition at a level of `t_level` time steps: `(B, 1, text_dim)` for a clip,
    /// `(B, t_level, text_dim)` (frame means) for frames.
    fn at(&self, t_level: usize) -> Tensor<3> {
        match self {
            Text::Clip(t) => t.clone().unsqueeze_dim::<3>(1),
            Text::Frames(f) => {
                let [b, tp, d] = f.dims();
                let k = (tp / t_level.max(1)).max(1);
                if k == 1 {
                    return f.clone().slice([0..b, 0..t_level.min(tp), 0..d]);
                }
                f.clone()
                    .slice([0..b, 0..t_level * k, 0..d])
                    .reshape([b, t_level, k, d])
                    .mean_dim(2)
                    .reshape([b, t_level, d])
            }
        }
    }
}

/// `S ⊙ T ⊙ x` with `S = Linear(n_ids → d)(s)` and `T = Linear(text_dim → d)(t)`, broadcast
/// over time (or per time step, for [`Text::Frames`]). Without a condition (Table 2's "without s, t") it is the identity.
#[derive(Module, Debug)]
pub struct Fusion {
    pub identity: Option<Linear>,
    pub text: Option<Linear>,
}

impl Fusion {
    pub fn new(
        n_ids: usize,
        text_dim: usize,
        d: usize,
        conditioned: bool,
        device: &Device,
    ) -> Self {
        Self {
            identity: conditioned.then(|| LinearConfig::new(n_ids, d).init(device)),
            text: conditioned.then(|| LinearConfig::new(text_dim, d).init(device)),
        }
    }

    /// This fusion with both biases set to 1, so that `S ⊙ T ⊙ x` starts near `x`.
    /// With the default initialisation `S ⊙ T` is about 0.02 in size, so the fused features
    /// enter the transformer some 50× below its unit-size sinusoidal positions and the
    /// content is drowned until the weights grow (see [`crate::Stage1Config::fusion_unit_init`]).
    pub fn with_unit_biases(self) -> Self {
        let mut f = self;
        // `ones_like` makes a fresh tensor: keep the parameter trainable as it was (a bias
        // that silently stopped training would also train again after a resume).
        let unit = |l: &mut Linear| {
            if let Some(b) = l.bias.take() {
                l.bias = Some(b.map(|t| {
                    let trainable = t.is_require_grad();
                    t.ones_like().set_require_grad(trainable)
                }));
            }
        };
        if let Some(l) = f.identity.as_mut() {
            unit(l);
        }
        if let Some(l) = f.text.as_mut() {
            unit(l);
        }
        f
    }

    /// (B, T, d), (B, n_ids), text (B, text_dim) or (B, T_p, text_dim) → (B, T, d)
    pub fn forward(&self, x: Tensor<3>, identity: &Tensor<2>, text: &Text) -> Tensor<3> {
        match (&self.identity, &self.text) {
            (Some(s), Some(t)) => {
                let s = s.forward(identity.clone()).unsqueeze_dim::<3>(1);
                let t = match text {
                    // Exactly the paper's broadcast (and the first layout's numbers).
                    Text::Clip(c) => t.forward(c.clone()).unsqueeze_dim::<3>(1),
                    Text::Frames(_) => t.forward(text.at(x.dims()[1])),
                };
                x * s * t
            }
            _ => x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-frame norm against numbers worked by hand, and the time norm beside it: the
    /// frame `(1, 2, 3)` over its channels is `(−1.2247, 0, 1.2247)` (population variance 2/3)
    /// before `γ, β`, the constant frame `(5, 5, 5)` is zeros; over time each channel `(a, 5)`
    /// is `(−1, 1)`.
    #[test]
    fn the_frame_norm_normalises_each_frame_over_its_channels() {
        let device = Device::flex();
        let x = Tensor::<3>::from_data(
            TensorData::new(vec![1.0f32, 5.0, 2.0, 5.0, 3.0, 5.0], [1, 3, 2]),
            &device,
        );
        let mask = Mask::new(&[2], 2, &device);
        let mut n = MaskedInstanceNorm::new(3, &device);
        n.gamma = Param::from_tensor(Tensor::from_data([2.0f32, 1.0, 1.0], &device));
        n.beta = Param::from_tensor(Tensor::from_data([0.5f32, 0.0, 0.0], &device));
        let time: Vec<f32> = n
            .forward(x.clone(), &mask)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        // Each channel (a, 5) over time: (−1, 1), then γ = (2, 1, 1), β = (0.5, 0, 0).
        for (got, want) in time.iter().zip([-1.5f32, 2.5, -1.0, 1.0, -1.0, 1.0]) {
            assert!((got - want).abs() < 1e-5, "{time:?}");
        }
        n.over = NormOver::Frame;
        let frame: Vec<f32> = n.forward(x, &mask).into_data().try_to_vec::<f32>().unwrap();
        let k = 1.0 / (2.0f32 / 3.0 + 1e-5).sqrt();
        // Frame 0 is (1, 2, 3): (−k, 0, k); frame 1 is (5, 5, 5): all zero before γ, β.
        let want = [2.0 * -k + 0.5, 0.5, 0.0, 0.0, k, 0.0];
        for (got, want) in frame.iter().zip(want) {
            assert!((got - want).abs() < 1e-5, "{frame:?}");
        }
    }

    /// `Stage1Config::norm` reaches every down and up block of both stages.
    #[test]
    fn the_configured_norm_reaches_every_block() {
        let device = Device::flex();
        let c = crate::Stage1Config {
            norm: NormOver::Frame,
            ..crate::Stage1Config::tiny()
        };
        let s1 = c.init(&device);
        let s2 = crate::Stage2Config::preset(crate::Preset::Tiny).init(&c, &device);
        let mut seen = 0;
        for e in [&s1.encoder, &s2.encoder] {
            let mut norms: Vec<&MaskedInstanceNorm> = e.down.iter().map(|b| &b.norm).collect();
            norms.extend(e.top.as_ref().map(|t| &t.down.norm));
            norms.extend(e.bottom.up_top.as_ref().map(|u| &u.norm));
            for n in norms {
                assert_eq!(n.over, NormOver::Frame);
                seen += 1;
            }
        }
        for u in s1.decoder.up_top.iter().chain(&s1.decoder.up_bottom) {
            assert_eq!(u.norm.over, NormOver::Frame);
            seen += 1;
        }
        assert_eq!(seen, 2 * 5 + 7);
    }

    /// The formula, written out, for every `(t, d)` asked for in turn: the table kept for one
    /// shape is never handed out for another, and a second call gives the same table.
    #[test]
    fn sinusoid_tables_follow_the_formula_per_shape() {
        let device = Device::flex();
        for (t, d) in [(5usize, 4usize), (3, 6), (5, 4), (7, 2)] {
            let got = sinusoids(t, d, &device)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(got.len(), t * d);
            for p in 0..t {
                for i in 0..d {
                    let w = 1.0 / 10000f64.powf((i / 2 * 2) as f64 / d as f64);
                    let want = if i % 2 == 0 {
                        (p as f64 * w).sin()
                    } else {
                        (p as f64 * w).cos()
                    };
                    assert!(
                        (got[p * d + i] as f64 - want).abs() < 1e-6,
                        "({t}, {d}) at [{p}, {i}]: {} against {want}",
                        got[p * d + i]
                    );
                }
            }
        }
    }
}
