//! `recordings.png`: a frame strip of one recording's generated face over 4 s, above its
//! loudness and jaw opening on the same time axis, pauses shaded.

use metrics::loudness::{self, PauseRule};

use super::recordings::Recording;
use super::*;

/// Frames in the strip's window (4 s at 25 fps), faces drawn, and each face's size (px).
const WINDOW: usize = 100;
const FACES: usize = 10;
const FACE_PX: usize = 176;
const CHART_PX: usize = 200;
const FPS: f64 = corpus::FPS as f64;

/// The recording the strip shows: the one with the most pause frames among those at least a
/// window long (else the longest).
pub(super) fn pick(recs: &[Recording]) -> Option<usize> {
    let long = |r: &Recording| r.follow.frames >= WINDOW;
    (0..recs.len())
        .filter(|&i| long(&recs[i]))
        .max_by_key(|&i| (recs[i].follow.pause_frames, std::cmp::Reverse(i)))
        .or_else(|| (0..recs.len()).max_by_key(|&i| recs[i].follow.frames))
}

/// The window's first frame: the one with the most of both speech and pause frames in it
/// (min of the two counts; the earliest on ties).
pub(super) fn window_start(pause: &[bool]) -> usize {
    let last = pause.len().saturating_sub(WINDOW);
    (0..=last)
        .max_by_key(|&s| {
            let p = pause[s..(s + WINDOW).min(pause.len())]
                .iter()
                .filter(|&&x| x)
                .count();
            let n = WINDOW.min(pause.len() - s);
            (p.min(n - p), std::cmp::Reverse(s))
        })
        .unwrap_or(0)
}

/// Writes the strip of `rec` (its generated parameters, decoded with its condition's shape)
/// to `path`.
pub(super) fn write_strip(cx: &EvalContext<'_>, rec: &Recording, path: &Path) -> Result<()> {
    let c = (cx.data.split.test.iter().copied())
        .find(|&c| cx.data.corpus.clips()[c].name == rec.condition)
        .ok_or_else(|| Error::msg(format!("{}: condition not in the split", rec.condition)))?;
    let audio = speech::load_16k(&rec.file)?.samples;
    let frames = rec.follow.frames;
    let rule = PauseRule::default();
    let db = loudness::frame_db(&audio, corpus::SAMPLE_RATE, corpus::FPS, frames);
    let pause = loudness::pauses(&db, &rule);
    let start = window_start(&pause);
    let end = (start + WINDOW).min(frames);
    let verts = cx.decode(&rec.params[start * FRAME_DIM..end * FRAME_DIM], c)?;
    let img = compose(
        cx,
        &verts,
        start,
        &loudness::envelope(&db, &rule),
        rec,
        &pause,
    )?;
    img.save_png(path)?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// The faces in a row, the chart below, a title above.
fn compose(
    cx: &EvalContext<'_>,
    verts: &[f32],
    start: usize,
    env: &[f64],
    rec: &Recording,
    pause: &[bool],
) -> Result<Image> {
    let model = crate::assets::load_flame(cx.a.flame.as_deref())?;
    let mut renderer = MeshRenderer::new(&model.faces, model.n_verts)?;
    if let Some(paint) = crate::assets::face_paint(&model, cx.a.flame.as_deref()) {
        renderer.set_paint(paint)?;
    }
    let cam = Camera {
        width: FACE_PX,
        height: FACE_PX,
        distance: 0.55,
        ..Camera::default()
    }
    .centred_on(&model.v_template);
    let shown = verts.len() / (model.n_verts * 3);
    let (w, title_px) = (FACES * FACE_PX, 28);
    let mut img = Image::new(w, title_px + FACE_PX + CHART_PX + 24, [255, 255, 255]);
    let name = rec.file.file_name().unwrap_or_default().to_string_lossy();
    let title = format!(
        "{name}: {:.1}-{:.1} s, generated under \"{}\" ({}); pauses shaded",
        start as f64 / FPS,
        (start + shown) as f64 / FPS,
        rec.text,
        rec.subject
    );
    img.text(6, 8, &title, 1, [0, 0, 0]);
    let step = shown.div_ceil(FACES).max(1);
    for k in 0..FACES.min(shown.div_ceil(step)) {
        let f = k * step + step / 2;
        let f = f.min(shown - 1);
        let v3 = model.n_verts * 3;
        let face = renderer.render(&verts[f * v3..(f + 1) * v3], None, &cam)?;
        img.paste(&face, k * FACE_PX, title_px);
        let label = format!("{:.2} s", (start + f) as f64 / FPS);
        img.text(k * FACE_PX + 4, title_px + 4, &label, 1, [40, 40, 40]);
    }
    let y0 = title_px + FACE_PX + 8;
    chart(&mut img, y0, start, shown, env, &rec.jaw, pause);
    Ok(img)
}

/// Loudness (grey) and jaw opening (red), each scaled to its own range in the window.
fn chart(
    img: &mut Image,
    y0: usize,
    start: usize,
    shown: usize,
    env: &[f64],
    jaw: &[f64],
    pause: &[bool],
) {
    let w = img.width as f64;
    let px = |f: usize| (f as f64 + 0.5) * w / shown as f64;
    for f in 0..shown {
        if pause[start + f] {
            let (a, b) = (
                px(f) - w / shown as f64 / 2.0,
                px(f) + w / shown as f64 / 2.0,
            );
            for x in a.max(0.0) as usize..(b as usize).min(img.width) {
                for y in y0..y0 + CHART_PX {
                    img.set(x, y, [220, 232, 250]);
                }
            }
        }
    }
    for (series, color) in [(env, [110, 110, 110]), (jaw, [200, 30, 30])] {
        let s = &series[start..start + shown];
        let (lo, hi) = s
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &x| (a.0.min(x), a.1.max(x)));
        let span = (hi - lo).max(1e-12);
        let pts: Vec<(f64, f64)> = (0..shown)
            .map(|f| {
                let y = y0 as f64 + 10.0 + (1.0 - (s[f] - lo) / span) * (CHART_PX - 20) as f64;
                (px(f), y)
            })
            .collect();
        crate::plot::polyline(img, &pts, color);
    }
    let y = y0 + CHART_PX + 4;
    img.text(6, y, "loudness (dB, grey)", 1, [110, 110, 110]);
    img.text(200, y, "jaw opening (red)", 1, [200, 30, 30]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_holds_both_speech_and_pause() {
        // 300 frames: speech, then a pause from 150 to 190, speech again.
        let pause: Vec<bool> = (0..300).map(|f| (150..190).contains(&f)).collect();
        let s = window_start(&pause);
        // Any start in 90..=150 holds all 40 pause frames (60 speech): the earliest wins.
        assert_eq!(s, 90);
        assert_eq!(window_start(&[true; 20]), 0);
    }
}
