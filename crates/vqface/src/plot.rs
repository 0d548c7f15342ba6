//! Loss curves as PNG (log-scale y), drawn with the renderer's image type.

use std::path::Path;

use crate::error::{Context, Result};
use render::Image;

/// Reads `(step, value)` series from a training `log.csv`: step rows of column `column`.
pub fn read_series(log: &Path, column: &str) -> Result<Vec<(f64, f64)>> {
    let text =
        std::fs::read_to_string(log).with_context(|| format!("reading {}", log.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == column)
        .with_context(|| format!("{}: no column {column:?}", log.display()))?;
    let mut out = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if f.first() != Some(&"step") {
            continue;
        }
        if let (Some(s), Some(v)) = (
            f.get(2).and_then(|s| s.parse::<f64>().ok()),
            f.get(col).and_then(|s| s.parse::<f64>().ok()),
        ) && v.is_finite()
            && v > 0.0
        {
            out.push((s, v));
        }
    }
    Ok(out)
}

const COLORS: [[u8; 3]; 5] = [
    [30, 90, 200],
    [220, 80, 30],
    [40, 160, 60],
    [150, 60, 180],
    [120, 120, 120],
];

/// Plots named series on one log-scale chart.
pub fn plot(series: &[(&str, Vec<(f64, f64)>)], title: &str, path: &Path) -> Result<()> {
    let (w, h, m) = (720usize, 420usize, 50usize);
    let mut img = Image::new(w, h, [255, 255, 255]);
    let pts: Vec<&(f64, f64)> = series.iter().flat_map(|s| s.1.iter()).collect();
    if pts.is_empty() {
        img.text(m, h / 2, "no data yet", 2, [0, 0, 0]);
        img.save_png(path)?;
        return Ok(());
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| {
        (a.0.min(p.1.log10()), a.1.max(p.1.log10()))
    });
    let (x1, y1) = (
        if x1 > x0 { x1 } else { x0 + 1.0 },
        if y1 > y0 { y1 } else { y0 + 1.0 },
    );
    let px = |x: f64| m as f64 + (x - x0) / (x1 - x0) * (w - 2 * m) as f64;
    let py = |y: f64| (h - m) as f64 - (y.log10() - y0) / (y1 - y0) * (h - 2 * m) as f64;
    for x in m..w - m {
        img.set(x, h - m, [0, 0, 0]);
    }
    for y in m..=h - m {
        img.set(m, y, [0, 0, 0]);
    }
    img.text(m, 12, title, 2, [0, 0, 0]);
    img.text(m, h - m + 8, &format!("step {x0:.0}"), 1, [0, 0, 0]);
    let right = format!("{x1:.0}");
    img.text(
        w - m - Image::text_width(&right, 1),
        h - m + 8,
        &right,
        1,
        [0, 0, 0],
    );
    img.text(4, m, &format!("{:.1e}", 10f64.powf(y1)), 1, [0, 0, 0]);
    img.text(
        4,
        h - m - 8,
        &format!("{:.1e}", 10f64.powf(y0)),
        1,
        [0, 0, 0],
    );
    for (k, (name, s)) in series.iter().enumerate() {
        let c = COLORS[k % COLORS.len()];
        img.text(w - m - 160, m + 14 * k, name, 1, c);
        let pixels: Vec<(f64, f64)> = s.iter().map(|p| (px(p.0), py(p.1))).collect();
        polyline(&mut img, &pixels, c);
    }
    img.save_png(path)?;
    Ok(())
}

/// Joins points given in pixels with one-pixel lines; what falls outside `img` is left out.
pub fn polyline(img: &mut Image, pts: &[(f64, f64)], c: [u8; 3]) {
    let (w, h) = (img.width, img.height);
    for pair in pts.windows(2) {
        let ((ax, ay), (bx, by)) = (pair[0], pair[1]);
        let n = ((bx - ax).abs().max((by - ay).abs()) as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (ax + (bx - ax) * t, ay + (by - ay) * t);
            if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                img.set(x as usize, y as usize, c);
            }
        }
    }
}

/// `loss.png` beside a stage's `log.csv`.
pub fn loss_curve(stage_dir: &Path, title: &str) -> Result<std::path::PathBuf> {
    let log = stage_dir.join("log.csv");
    let series: Vec<(&str, Vec<(f64, f64)>)> = ["total", "expression", "jaw", "bottom", "top"]
        .iter()
        .filter_map(|c| read_series(&log, c).ok().map(|s| (*c, s)))
        .filter(|(_, s)| !s.is_empty())
        .collect();
    let out = stage_dir.join("loss.png");
    plot(&series, title, &out)?;
    Ok(out)
}
