//! The hierarchical `Encoder` shared by stage 1 (face → latents, SPEC §3.1–3.2) and stage 2
//! (speech → latents, SPEC §4.1), and the stage-1 `Decoder` (SPEC §3.3).

use burn::module::Module;
use burn::nn::conv::Conv1d;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};

use crate::blocks::{DownBlock, Fusion, Masks, Text, UpBlock, replicate_pad, to_channels};
use crate::transformer::Transformer;

/// Down path, top level and bottom fusion.
#[derive(Module, Debug)]
pub struct Encoder {
    /// Down path to T/8: `c_in → d → d → d` (stage 1: 103 → d; stage 2, after its speech
    /// projection: d → d).
    pub down: Vec<DownBlock>,
    /// The top level `F_top = Down(F_bottom)` → fusion → transformer = `z_top` (absent in the
    /// variants without `Q_top`).
    pub top: Option<TopLevel>,
    /// The bottom fusion: `S ⊙ T ⊙ (Linear(Up(Q_top)) + F_bottom)` → transformer = `z_bottom`.
    pub bottom: BottomLevel,
}

/// The encoder's top level.
#[derive(Module, Debug)]
pub struct TopLevel {
    /// d → d, T/8 → T/16.
    pub down: DownBlock,
    pub fusion: Fusion,
    pub transformer: Transformer,
}

/// The encoder's bottom level.
#[derive(Module, Debug)]
pub struct BottomLevel {
    /// `Linear(Up(Q_top))`, T/16 → T/8 (absent without the top level).
    pub up_top: Option<UpBlock>,
    pub linear_top: Option<Linear>,
    pub fusion: Fusion,
    pub transformer: Transformer,
}

/// The three down blocks `c_in → d → d → d`.
pub fn down_path(c_in: usize, d: usize, device: &Device) -> Vec<DownBlock> {
    vec![
        DownBlock::new(c_in, d, device),
        DownBlock::new(d, d, device),
        DownBlock::new(d, d, device),
    ]
}

// The constructors take the fusion and transformer as closures so that parameters are drawn
// in field order (a seed gives the model it gave before the modules were grouped).
impl TopLevel {
    pub fn new(
        d: usize,
        fusion: impl FnOnce() -> Fusion,
        transformer: impl FnOnce() -> Transformer,
        device: &Device,
    ) -> Self {
        Self {
            down: DownBlock::new(d, d, device),
            fusion: fusion(),
            transformer: transformer(),
        }
    }
}

impl BottomLevel {
    /// `top`: whether `Q_top` conditions this level.
    pub fn new(
        d: usize,
        top: bool,
        fusion: impl FnOnce() -> Fusion,
        transformer: impl FnOnce() -> Transformer,
        device: &Device,
    ) -> Self {
        Self {
            up_top: top.then(|| UpBlock::new(d, d, device)),
            linear_top: top.then(|| LinearConfig::new(d, d).init(device)),
            fusion: fusion(),
            transformer: transformer(),
        }
    }
}

impl Encoder {
    /// Every down and up block's norm takes its statistics over `over`.
    pub fn set_norm(&mut self, over: crate::blocks::NormOver) {
        for b in &mut self.down {
            b.norm.over = over;
        }
        if let Some(t) = &mut self.top {
            t.down.norm.over = over;
        }
        if let Some(u) = &mut self.bottom.up_top {
            u.norm.over = over;
        }
    }

    /// Down path and top level: `x (B, c_in, T_p)` → `(F_bottom (B, d, T/8), z_top (B, T/16, d))`.
    pub fn top(
        &self,
        x: Tensor<3>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Text,
    ) -> (Tensor<3>, Option<Tensor<3>>) {
        let f_bottom = self.down(x, masks);
        let z_top = self.top_level(f_bottom.clone(), masks, identity, text);
        (f_bottom, z_top)
    }

    /// Down path: `x (B, c_in, T_p)` → `F_bottom (B, d, T/8)`.
    pub fn down(&self, x: Tensor<3>, masks: &Masks) -> Tensor<3> {
        let mut x = x;
        for (i, block) in self.down.iter().enumerate() {
            x = block.forward(x, masks.level(i));
        }
        x
    }

    /// Top level: `F_bottom (B, d, T/8)` → `z_top (B, T/16, d)` (`None` without `Q_top`).
    pub fn top_level(
        &self,
        f_bottom: Tensor<3>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Text,
    ) -> Option<Tensor<3>> {
        self.top.as_ref().map(|top| {
            let f_top = to_channels(top.down.forward(f_bottom, masks.bottom())); // (B, T/16, d)
            top.transformer
                .forward(top.fusion.forward(f_top, identity, text), masks.top())
        })
    }

    /// Bottom fusion: `F_bottom (B, d, T/8)` and the quantised `Q_top (B, T/16, d)` →
    /// `z_bottom (B, T/8, d)`.
    pub fn bottom(
        &self,
        f_bottom: Tensor<3>,
        q_top: Option<&Tensor<3>>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Text,
    ) -> Tensor<3> {
        let level = &self.bottom;
        let mut x = to_channels(f_bottom); // (B, T/8, d)
        if let (Some(q), Some(up), Some(lin)) = (q_top, &level.up_top, &level.linear_top) {
            let u = up.forward(to_channels(q.clone()), masks.top(), masks.bottom());
            x = lin.forward(to_channels(u)) + x;
        }
        level
            .transformer
            .forward(level.fusion.forward(x, identity, text), masks.bottom())
    }
}

/// The stage-1 decoder: `F'_rec = S ⊙ T ⊙ (Linear(Up⁴(Q_top)) + Up³(Q_bottom))` →
/// transformer → `Conv1d(d → 103, k = 3, replicate)`.
#[derive(Module, Debug)]
pub struct Decoder {
    /// `Up⁴`, T/16 → T (empty without the top level).
    pub up_top: Vec<UpBlock>,
    pub linear_top: Option<Linear>,
    /// `Up³`, T/8 → T.
    pub up_bottom: Vec<UpBlock>,
    pub fusion: Fusion,
    pub transformer: Transformer,
    pub output: Conv1d,
}

impl Decoder {
    /// Every up block's norm takes its statistics over `over`.
    pub fn set_norm(&mut self, over: crate::blocks::NormOver) {
        for u in self.up_top.iter_mut().chain(&mut self.up_bottom) {
            u.norm.over = over;
        }
    }

    /// `Q_top (B, T/16, d)`, `Q_bottom (B, T/8, d)` → `(B, T_p, 103)` in the model's face space.
    pub fn forward(
        &self,
        q_top: Option<&Tensor<3>>,
        q_bottom: &Tensor<3>,
        masks: &Masks,
        identity: &Tensor<2>,
        text: &Text,
    ) -> Tensor<3> {
        let mut b = to_channels(q_bottom.clone());
        for (i, up) in self.up_bottom.iter().enumerate() {
            b = up.forward(b, masks.level(3 - i), masks.level(2 - i));
        }
        let mut x = to_channels(b); // (B, T, d)
        if let (Some(q), Some(lin)) = (q_top, &self.linear_top) {
            let mut t = to_channels(q.clone());
            for (i, up) in self.up_top.iter().enumerate() {
                t = up.forward(t, masks.level(4 - i), masks.level(3 - i));
            }
            x = lin.forward(to_channels(t)) + x;
        }
        let h = self
            .transformer
            .forward(self.fusion.forward(x, identity, text), masks.frames());
        let h = to_channels(h);
        let y = match crate::inference::output_conv(&self.output, h.clone(), masks.frames()) {
            Some(y) => y,
            None => self
                .output
                .forward(replicate_pad(masks.frames().fill_padding(h))),
        };
        to_channels(y)
    }
}
