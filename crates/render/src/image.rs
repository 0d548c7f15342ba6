//! RGB images: PNG output, pasting, and text labels (8×8 bitmap font).

use std::path::Path;

use font8x8::UnicodeFonts;

use crate::RenderError;

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: usize, height: usize, fill: [u8; 3]) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&fill);
        }
        Self { width, height, rgb }
    }

    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    pub fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Copies `other` with its top-left corner at (x, y), clipped.
    pub fn paste(&mut self, other: &Image, x: usize, y: usize) {
        for oy in 0..other.height {
            for ox in 0..other.width {
                self.set(x + ox, y + oy, other.get(ox, oy));
            }
        }
    }

    /// Draws `text` with its top-left at (x, y), each font pixel `scale` pixels wide.
    pub fn text(&mut self, x: usize, y: usize, text: &str, scale: usize, color: [u8; 3]) {
        let mut cx = x;
        for ch in text.chars() {
            let glyph = font8x8::BASIC_FONTS
                .get(ch)
                .or_else(|| font8x8::BASIC_FONTS.get('?'))
                .unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.set(cx + col * scale + sx, y + row * scale + sy, color);
                            }
                        }
                    }
                }
            }
            cx += 8 * scale;
        }
    }

    /// Pixel width of `text` at `scale`.
    pub fn text_width(text: &str, scale: usize) -> usize {
        text.chars().count() * 8 * scale
    }

    /// Places images side by side, each with a label above it.
    pub fn side_by_side(panels: &[Image], labels: &[&str]) -> Image {
        let label_h = 28;
        let w: usize = panels.iter().map(|p| p.width).sum();
        let h = panels.iter().map(|p| p.height).max().unwrap_or(0) + label_h;
        let mut out = Image::new(w, h, [255, 255, 255]);
        let mut x = 0;
        for (i, p) in panels.iter().enumerate() {
            out.paste(p, x, label_h);
            if let Some(l) = labels.get(i) {
                let tw = Image::text_width(l, 2);
                out.text(x + p.width.saturating_sub(tw) / 2, 6, l, 2, [20, 20, 20]);
            }
            x += p.width;
        }
        out
    }

    /// Encodes as PNG bytes.
    pub fn png_bytes(&self) -> Vec<u8> {
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().expect("in-memory PNG header");
            w.write_image_data(&self.rgb).expect("in-memory PNG data");
        }
        buf
    }

    /// Writes a PNG through a temporary file and a rename.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        formats::write_atomic(path, &self.png_bytes()).map_err(|e| RenderError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}
