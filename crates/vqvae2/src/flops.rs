//! Floating-point operations of one call, counted from the model's shapes: the roofline of
//! `tools/bench.sh` divides them by the measured time and by the machine's matmul rate.
//!
//! Counted: every matrix product and convolution, a multiply-add being two operations (the
//! linear layers, the convolutions and transposed convolutions, attention's `Q Kᵀ` and
//! `A V`, the nearest-code distances `‖z‖² − 2 z Cᵀ + ‖C‖²` as their product, the lookup
//! projections, the lip-vertex metric). Not counted: element-wise work, norms, softmax,
//! pooling, biases; they are memory-bound and below 2 % of the products at the paper's size.
//! A training step counts three forward passes (the backward pass computes two products per
//! forward product: the gradients of the input and of the weight), the usual convention.

use crate::config::Stage1Config;
use crate::stage1::Stage1;
use crate::stage2::Stage2Config;

/// `rows × (i → o)` linear layer.
fn linear(rows: usize, i: usize, o: usize) -> f64 {
    2.0 * rows as f64 * i as f64 * o as f64
}

/// A kernel-3 convolution `c_in → c_out` over `positions` input frames (for the transposed
/// convolution of an up block each input frame reaches three outputs: the same count).
fn conv3(positions: usize, c_in: usize, c_out: usize) -> f64 {
    3.0 * linear(positions, c_in, c_out)
}

/// One post-norm transformer stack of `layers` over `l` positions of width `d`: the
/// `Q`, `K`, `V` and output projections, `Q Kᵀ` and `A V` over all heads, the feed-forward.
pub fn transformer(layers: usize, l: usize, d: usize, d_ff: usize) -> f64 {
    let per_layer = linear(l, d, 3 * d)
        + 2.0 * linear(l, d, l) // Q Kᵀ then A V: each l × l × d over the heads together
        + linear(l, d, d)
        + linear(l, d, d_ff)
        + linear(l, d_ff, d);
    layers as f64 * per_layer
}

/// Nearest-code distances of `l` latents of width `d` against `k` codes (through the
/// low-dimensional lookup's projections when `code_dim` is set).
pub fn quantizer(l: usize, d: usize, k: usize, code_dim: Option<usize>) -> f64 {
    match code_dim {
        Some(c) => linear(l, d, c) + linear(l, c, k) + linear(l, c, d),
        None => linear(l, d, k),
    }
}

/// One fusion `S ⊙ T ⊙ x`: the two condition projections, once per item (none without
/// `s, t`).
fn fusion(c: &Stage1Config) -> f64 {
    if !c.variant.uses_condition() {
        return 0.0;
    }
    linear(1, c.n_ids, c.d_model) + linear(1, c.text_dim, c.d_model)
}

/// Frames of each level for `t` frames: `[T_p, T_p/2, T_p/4, T_p/8, T_p/16]`.
fn levels(t: usize) -> [usize; 5] {
    let tp = Stage1::padded_len(t);
    [tp, tp / 2, tp / 4, tp / 8, tp / 16]
}

/// The encoder after its input (down path from `c_in`, top level, `Q_top`, bottom level,
/// `Q_bottom`), per item.
fn encoder(
    c: &Stage1Config,
    c_in: usize,
    t: usize,
    top_layers: usize,
    bottom_layers: usize,
) -> f64 {
    let d = c.d_model;
    let l = levels(t);
    let mut f = conv3(l[0], c_in, d) + conv3(l[1], d, d) + conv3(l[2], d, d);
    if c.variant.uses_top() {
        f += conv3(l[3], d, d) + fusion(c) + transformer(top_layers, l[4], d, c.d_ff);
        f += quantizer(l[4], d, c.top_codes, c.code_dim);
        f += conv3(l[4], d, d) + linear(l[3], d, d); // Linear(Up(Q_top))
    }
    f += fusion(c) + transformer(bottom_layers, l[3], d, c.d_ff);
    f + quantizer(l[3], d, c.bottom_codes, c.code_dim)
}

/// The stage-1 decoder, per item: `Up³(Q_bottom)`, `Linear(Up⁴(Q_top))`, fusion,
/// transformer, output convolution.
fn decoder(c: &Stage1Config, t: usize) -> f64 {
    let d = c.d_model;
    let l = levels(t);
    let mut f = conv3(l[3], d, d) + conv3(l[2], d, d) + conv3(l[1], d, d);
    if c.variant.uses_top() {
        f += conv3(l[4], d, d) + conv3(l[3], d, d) + conv3(l[2], d, d) + conv3(l[1], d, d);
        f += linear(l[0], d, d);
    }
    f + fusion(c) + transformer(c.decoder_layers, l[0], d, c.d_ff) + conv3(l[0], d, c.face_dim)
}

/// The stage-1 forward pass of `b` items of `t` frames (loss terms included).
pub fn stage1_forward(c: &Stage1Config, b: usize, t: usize) -> f64 {
    let enc = encoder(c, c.face_dim, t, c.top_layers, c.bottom_layers);
    let lip = if c.w_lip > 0.0 {
        linear(t, c.face_dim, c.face_dim)
    } else {
        0.0
    };
    b as f64 * (enc + decoder(c, t) + lip)
}

/// One stage-1 training step of `b` items of `t` frames: forward and backward.
pub fn stage1_train_step(c: &Stage1Config, b: usize, t: usize) -> f64 {
    3.0 * stage1_forward(c, b, t)
}

/// Generating one window of `frames` frames (one sample): the speech projection, stage 2's
/// encoder with its code choice, the frozen decoder; twice the encoder under guidance.
pub fn generation(c1: &Stage1Config, c2: &Stage2Config, frames: usize) -> f64 {
    let tp = Stage1::padded_len(frames);
    let passes = if c2.guidance != 1.0 { 2.0 } else { 1.0 };
    let enc = linear(tp, c2.speech_dim, c1.d_model)
        + encoder(c1, c1.d_model, frames, c2.top_layers, c2.bottom_layers);
    passes * enc + decoder(c1, frames)
}

/// The nearest-code search of `n` latents against `k` codes of width `d` (the product form).
pub fn codebook_lookup(n: usize, k: usize, d: usize) -> f64 {
    linear(n, d, k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Variant;

    /// A tiny model counted by hand, product by product, beside the function's count.
    /// d = 4, d_ff = 8, face 3, 2 ids, text 5, one layer per stack, K_top 2, K_bottom 3,
    /// T = 16 frames (levels 16, 8, 4, 2, 1).
    fn tiny() -> Stage1Config {
        Stage1Config {
            d_model: 4,
            d_ff: 8,
            face_dim: 3,
            n_ids: 2,
            text_dim: 5,
            top_layers: 1,
            bottom_layers: 1,
            decoder_layers: 1,
            n_heads: 2,
            top_codes: 2,
            bottom_codes: 3,
            w_lip: 0.0,
            code_dim: None,
            ..Stage1Config::default()
        }
    }

    /// One transformer layer over l positions at d = 4, d_ff = 8:
    /// QKV 2·l·4·12, QKᵀ 2·l·l·4, AV 2·l·l·4, out 2·l·4·4, FFN 2·l·4·8 + 2·l·8·4.
    fn layer(l: f64) -> f64 {
        2.0 * l * 4.0 * 12.0 + 2.0 * 2.0 * l * l * 4.0 + 2.0 * l * 16.0 + 2.0 * 2.0 * l * 32.0
    }

    #[test]
    fn the_tiny_stage1_forward_matches_a_hand_count() {
        let c = tiny();
        let fusion = 2.0 * 2.0 * 4.0 + 2.0 * 5.0 * 4.0; // 56
        // Encoder: convs 3→4 over 16, 4→4 over 8 and 4; the top level's conv over 2;
        // top transformer at 1; Q_top 2·1·4·2; Up(Q_top) from 1, Linear at 2; bottom
        // transformer at 2; Q_bottom 2·2·4·3.
        let encoder = 6.0 * 16.0 * 12.0
            + 6.0 * 8.0 * 16.0
            + 6.0 * 4.0 * 16.0
            + 6.0 * 2.0 * 16.0
            + fusion
            + layer(1.0)
            + 2.0 * 1.0 * 4.0 * 2.0
            + 6.0 * 1.0 * 16.0
            + 2.0 * 2.0 * 16.0
            + fusion
            + layer(2.0)
            + 2.0 * 2.0 * 4.0 * 3.0;
        // Decoder: Up³ from 2, 4, 8; Up⁴ from 1, 2, 4, 8; Linear at 16; transformer at 16;
        // output conv 4→3 over 16.
        let decoder = 6.0 * 16.0 * (2.0 + 4.0 + 8.0)
            + 6.0 * 16.0 * (1.0 + 2.0 + 4.0 + 8.0)
            + 2.0 * 16.0 * 16.0
            + fusion
            + layer(16.0)
            + 6.0 * 16.0 * 12.0;
        let want = 2.0 * (encoder + decoder);
        assert_eq!(stage1_forward(&c, 2, 16), want);
        assert_eq!(stage1_train_step(&c, 2, 16), 3.0 * want);
        // 13 frames pad to 16: the same count.
        assert_eq!(stage1_forward(&c, 2, 13), want);
    }

    #[test]
    fn the_lookup_projection_lip_term_and_variant_are_counted() {
        let mut c = tiny();
        let base = stage1_forward(&c, 1, 16);
        c.w_lip = 1.0;
        assert_eq!(stage1_forward(&c, 1, 16) - base, 2.0 * 16.0 * 3.0 * 3.0);
        c.w_lip = 0.0;
        c.code_dim = Some(2);
        // Q_top at 1 position: 2·4·2 + 2·2·2 + 2·2·4 = 40 instead of 2·4·2 = 16; Q_bottom at
        // 2 positions: 2·2·(4·2 + 2·3 + 2·4) = 88 instead of 2·2·4·3 = 48.
        assert_eq!(
            stage1_forward(&c, 1, 16) - base,
            (40.0 - 16.0) + (88.0 - 48.0)
        );
        c.code_dim = None;
        c.variant = Variant::NoQtop;
        let no_top = stage1_forward(&c, 1, 16);
        // Without Q_top: no top conv, fusion, transformer, Q_top, Up/Linear in the encoder,
        // no Up⁴ and Linear in the decoder.
        let top = 6.0 * 2.0 * 16.0 + 56.0 + layer(1.0) + 16.0 + 6.0 * 16.0 + 64.0;
        let dec_top = 6.0 * 16.0 * 15.0 + 512.0;
        assert_eq!(base - no_top, top + dec_top);
        c.variant = Variant::NoSt;
        // Without s, t: the three fusions' projections (56 each) are gone.
        assert_eq!(base - stage1_forward(&c, 1, 16), 3.0 * 56.0);
    }

    #[test]
    fn generation_counts_the_speech_projection_and_guidance() {
        let c1 = tiny();
        let c2 = Stage2Config {
            speech_dim: 6,
            top_layers: 1,
            bottom_layers: 1,
            ..Stage2Config::default()
        };
        let s1 = stage1_forward(&c1, 1, 16);
        // Stage 2's encoder takes d = 4 channels after its projection (6 → 4 over 16 frames)
        // where stage 1's takes the face's 3: the first conv differs by 6·16·4·(4 − 3).
        let want = s1 + 2.0 * 16.0 * 6.0 * 4.0 + 6.0 * 16.0 * 4.0 * 1.0;
        assert_eq!(generation(&c1, &c2, 16), want);
        let guided = Stage2Config {
            guidance: 2.0,
            ..c2.clone()
        };
        let enc = want - (stage1_forward(&c1, 1, 16) - encoder(&c1, 3, 16, 1, 1));
        assert_eq!(generation(&c1, &guided, 16) - want, enc);
        assert_eq!(
            codebook_lookup(16384, 256, 256),
            2.0 * 16384.0 * 256.0 * 256.0
        );
    }
}
