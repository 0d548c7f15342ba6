use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use render::panels::{HeatmapFrame, Panels, Sequence};
use render::{Camera, MeshRenderer, glb};

use vqface::assets::{ensure_parent, load_flame as load_model};

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Vertex sequence (T, V, 3), metres.
    #[arg(long)]
    verts: PathBuf,
    /// Mesh topology: FLAME .pkl or .npz (default: the synthetic head in data/).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Further sequences shown side by side with --verts (e.g. model A, model B).
    #[arg(long)]
    compare: Vec<PathBuf>,
    /// Panel labels, comma-separated (default: file names).
    #[arg(long)]
    labels: Option<String>,
    /// Colour --verts by per-vertex error against this ground truth (T, V, 3).
    #[arg(long)]
    heatmap_gt: Option<PathBuf>,
    /// With exactly one --compare: a third panel, --verts' mesh coloured by the per-vertex
    /// distance between the two (mm), e.g. one audio under two emotions.
    #[arg(long)]
    difference: bool,
    /// With --heatmap-gt or --difference and a .png output: a frame index, `mean` (the mean
    /// error on the mean frame) or `largest` (the frame whose mean per-vertex error or
    /// difference is largest; the still says which frame it is).
    #[arg(long, default_value = "mean")]
    heatmap_frame: HeatmapFrame,
    /// Top of the heatmap scale in millimetres (default: the largest error).
    #[arg(long)]
    heatmap_max_mm: Option<f32>,
    /// Audio to mux into the MP4.
    #[arg(long)]
    audio: Option<PathBuf>,
    /// Output: .mp4 (needs ffmpeg) or .png (one image: frame 0, or the heatmap).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every frame as PNG here (no ffmpeg needed).
    #[arg(long)]
    frames_dir: Option<PathBuf>,
    /// Also export the sequence as an animated .glb for the browser viewer.
    #[arg(long)]
    glb: Option<PathBuf>,
    /// Frame width and height in pixels.
    #[arg(long, default_value_t = 512)]
    size: usize,
    /// Camera distance in metres.
    #[arg(long, default_value_t = 0.75)]
    distance: f32,
    /// Camera yaw in degrees (positive shows the head's left side).
    #[arg(long, default_value_t = 0.0)]
    yaw: f32,
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
}

/// Frame sizes and rates `render` accepts (a 4096² frame is 48 MiB before supersampling).
pub const MIN_SIZE: usize = 16;
pub const MAX_SIZE: usize = 4096;
pub const MAX_FPS: f64 = 240.0;
/// Camera distances `render` accepts, in metres (the head is about 0.2 m across).
pub const MIN_DISTANCE: f32 = 0.05;
pub const MAX_DISTANCE: f32 = 100.0;

/// The flags checked before anything is read: sizes, rates and the camera in range, and no
/// flag given that this render would not use.
fn check(a: &RenderArgs) -> Result<()> {
    if a.out.is_none() && a.frames_dir.is_none() && a.glb.is_none() {
        bail!("nothing to write: give --out (.mp4 or .png), --frames-dir or --glb");
    }
    if !(MIN_SIZE..=MAX_SIZE).contains(&a.size) {
        bail!("--size {}: {MIN_SIZE} to {MAX_SIZE} pixels", a.size);
    }
    if !(a.fps.is_finite() && (1.0..=MAX_FPS).contains(&a.fps)) {
        bail!("--fps {}: 1 to {MAX_FPS} frames per second", a.fps);
    }
    // NaN, 0 or a huge yaw drew a blank picture without a word.
    if !(a.distance.is_finite() && (MIN_DISTANCE..=MAX_DISTANCE).contains(&a.distance)) {
        bail!(
            "--distance {}: {MIN_DISTANCE} to {MAX_DISTANCE} metres",
            a.distance
        );
    }
    if !(a.yaw.is_finite() && a.yaw.abs() <= 360.0) {
        bail!("--yaw {}: -360 to 360 degrees", a.yaw);
    }
    if a.difference && (a.compare.len() != 1 || a.heatmap_gt.is_some()) {
        bail!(
            "--difference: needs exactly one --compare and no --heatmap-gt (it colours their difference)"
        );
    }
    let heat = a.heatmap_gt.is_some() || a.difference;
    if a.heatmap_frame != HeatmapFrame::Mean && !heat {
        bail!("--heatmap-frame: not read without --heatmap-gt or --difference");
    }
    if let Some(m) = a.heatmap_max_mm {
        if !heat {
            bail!(
                "--heatmap-max-mm: not read without --heatmap-gt or --difference (it is the heatmap's scale)"
            );
        }
        if !(m.is_finite() && m > 0.0) {
            bail!("--heatmap-max-mm {m}: a positive number of millimetres");
        }
    }
    let mp4 = a
        .out
        .as_ref()
        .is_some_and(|o| o.extension().is_some_and(|e| e == "mp4"));
    if a.audio.is_some() && !mp4 && a.glb.is_none() {
        bail!("--audio: not read without an .mp4 --out (muxed into it) or --glb (named in it)");
    }
    let panels = 1 + a.compare.len();
    if let Some(l) = &a.labels {
        let n = l.split(',').count();
        if n != panels {
            bail!("--labels {l:?}: {n} labels for {panels} panels (--verts and each --compare)");
        }
    }
    Ok(())
}

pub fn run(a: RenderArgs) -> Result<()> {
    check(&a)?;
    let model = load_model(a.model.as_deref())?;
    let v = model.n_verts;
    let mut seqs = vec![Sequence::read(&a.verts, v)?];
    for p in a.out.iter().chain(&a.glb) {
        ensure_parent(p)?;
    }
    for c in &a.compare {
        seqs.push(Sequence::read(c, v)?);
    }
    let labels = (a.labels.as_ref()).map(|l| l.split(',').map(|s| s.trim().to_string()).collect());
    let mut renderer = MeshRenderer::new(&model.faces, v)?;
    if let Some(paint) = vqface::assets::face_paint(&model, a.model.as_deref()) {
        renderer.set_paint(paint)?;
    }
    let size = a.size + a.size % 2;
    let cam = Camera {
        width: size,
        height: size,
        distance: a.distance,
        yaw: a.yaw.to_radians(),
        ..Camera::default()
    }
    .centred_on(&model.v_template);
    if let Some(glb_path) = &a.glb {
        let audio = (a.audio.as_ref())
            .and_then(|p| p.file_name())
            .map(|n| n.to_string_lossy().to_string());
        let (verts, frames) = (&seqs[0].verts, seqs[0].frames);
        glb::write(
            glb_path,
            verts,
            frames,
            &model.faces,
            a.fps,
            audio.as_deref(),
        )?;
        eprintln!("wrote {} ({frames} frames)", glb_path.display());
    }
    let mut panels = Panels::new(&renderer, cam, seqs, labels)?;
    if let Some(p) = &a.heatmap_gt {
        let gt = Sequence::read(p, v)?;
        panels = panels.with_heatmap(&gt, a.heatmap_max_mm.map(|m| m / 1000.0))?;
    }
    if a.difference {
        panels = panels.with_difference(a.heatmap_max_mm.map(|m| m / 1000.0))?;
    }
    if let Some(out) = &a.out {
        write_out(&a, &panels, out)?;
    }
    if let Some(dir) = &a.frames_dir {
        panels.write_frames(dir)?;
        eprintln!("wrote {} PNG frames to {}", panels.frames(), dir.display());
    }
    Ok(())
}

/// `--out`: one still (.png) or the video (.mp4, with a progress bar).
fn write_out(a: &RenderArgs, panels: &Panels<'_>, out: &Path) -> Result<()> {
    let frames = panels.frames();
    match out.extension().and_then(|e| e.to_str()) {
        Some("png") => {
            panels.still(a.heatmap_frame)?.save_png(out)?;
            eprintln!("wrote {}", out.display());
        }
        Some("mp4") => {
            let bar = indicatif::ProgressBar::new(frames as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "rendering [{bar:30}] {pos}/{len} frames {per_sec}",
                )
                .expect("template"),
            );
            panels.write_mp4(out, a.fps, a.audio.as_deref(), &mut || bar.inc(1))?;
            bar.finish_and_clear();
            let with = if a.audio.is_some() {
                ", with audio"
            } else {
                ""
            };
            eprintln!(
                "wrote {} ({frames} frames at {} fps{with})",
                out.display(),
                a.fps
            );
        }
        _ => bail!("{}: --out must end in .mp4 or .png", out.display()),
    }
    Ok(())
}
