//! Per-vertex error heatmaps and their colour bar.

use crate::image::Image;

/// A perceptually ordered blue → cyan → yellow → red map of `t ∈ [0, 1]`.
pub fn heat(t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (0.0, [0.15, 0.20, 0.65]),
        (0.33, [0.10, 0.70, 0.85]),
        (0.66, [0.98, 0.85, 0.20]),
        (1.0, [0.85, 0.10, 0.10]),
    ];
    for w in stops.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if t <= b {
            let u = (t - a) / (b - a);
            return [
                ca[0] + (cb[0] - ca[0]) * u,
                ca[1] + (cb[1] - ca[1]) * u,
                ca[2] + (cb[2] - ca[2]) * u,
            ];
        }
    }
    stops[3].1
}

/// Per-vertex Euclidean error between two `V × 3` frames.
pub fn vertex_errors(pred: &[f32], gt: &[f32]) -> Vec<f32> {
    pred.chunks_exact(3)
        .zip(gt.chunks_exact(3))
        .map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .collect()
}

/// Colours for errors on a scale from 0 to `max`.
pub fn colors(errors: &[f32], max: f32) -> Vec<[f32; 3]> {
    let m = if max > 0.0 { max } else { 1.0 };
    errors.iter().map(|&e| heat(e / m)).collect()
}

/// A millimetre value with three significant digits (0.0123, 0.123, 1.23, 12.3).
pub fn mm_label(mm: f32) -> String {
    let digits = if mm <= 0.0 {
        1
    } else {
        (2 - mm.log10().floor() as i32).clamp(0, 6) as usize
    };
    format!("{mm:.digits$}")
}

/// Appends a vertical colour bar labelled 0 … `max_m` (given in metres, labelled in
/// millimetres) to the right of `img`.
pub fn with_colorbar(img: &Image, max_m: f32) -> Image {
    with_colorbar_titled(img, max_m, "error (mm)")
}

/// [`with_colorbar`] with another title under the bar (what the colours measure).
pub fn with_colorbar_titled(img: &Image, max_m: f32, title: &str) -> Image {
    // Wide enough for the title under the bar (it starts 16 px in).
    let bar_w = 120.max(24 + Image::text_width(title, 1));
    let mut out = Image::new(img.width + bar_w, img.height, [255, 255, 255]);
    out.paste(img, 0, 0);
    let (top, bottom) = (30, img.height.saturating_sub(30));
    let x0 = img.width + 16;
    for y in top..bottom {
        let t = 1.0 - (y - top) as f32 / (bottom - top).max(1) as f32;
        let c = heat(t).map(|v| (v * 255.0) as u8);
        for x in x0..x0 + 20 {
            out.set(x, y, c);
        }
    }
    let mm = max_m * 1000.0;
    out.text(
        x0 + 26,
        top.saturating_sub(4),
        &mm_label(mm),
        1,
        [20, 20, 20],
    );
    out.text(
        x0 + 26,
        (top + bottom) / 2,
        &mm_label(mm / 2.0),
        1,
        [20, 20, 20],
    );
    out.text(x0 + 26, bottom.saturating_sub(4), "0", 1, [20, 20, 20]);
    out.text(x0 - 4, bottom + 8, title, 1, [20, 20, 20]);
    out
}

#[cfg(test)]
mod tests {
    use super::mm_label;

    #[test]
    fn colour_bar_labels_keep_three_significant_millimetre_digits() {
        // Motion of a tenth of a millimetre must not print as "0.1" or "0.0".
        assert_eq!(mm_label(0.1234), "0.123");
        assert_eq!(mm_label(0.0123), "0.0123");
        assert_eq!(mm_label(1.5), "1.50");
        assert_eq!(mm_label(12.34), "12.3");
        assert_eq!(mm_label(0.0), "0.0");
    }
}
