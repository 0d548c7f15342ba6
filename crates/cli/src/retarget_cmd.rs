//! `cli retarget`: a vertex sequence → blendshape weights of a rig (JSON, Live Link Face CSV,
//! an animated .glb).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use flame::npy::NpyArray;

#[derive(clap::Args)]
pub struct RetargetArgs {
    /// Vertices (T, V, 3) .npy, e.g. `generate --verts`'s OUT/verts.npy (one sample).
    #[arg(long)]
    verts: PathBuf,
    /// A folder of OBJ targets (neutral.obj + one per blendshape) or a .glb with morph targets.
    #[arg(long)]
    targets: PathBuf,
    /// Smoothness: weight of ‖w − w_prev‖² relative to the targets' mean squared size.
    #[arg(long, default_value_t = 0.0)]
    smooth: f64,
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
    #[arg(long)]
    out: PathBuf,
}

/// Highest `--fps` (Live Link Face records at 60).
const MAX_FPS: f64 = 1000.0;

pub fn run(a: RetargetArgs) -> Result<()> {
    // Checked before anything is read or written (NaN and −5 were silently 0; 0 fps left an
    // empty output folder).
    if !(a.smooth.is_finite() && a.smooth >= 0.0) {
        bail!(
            "--smooth {}: a finite number ≥ 0 (0: no smoothing)",
            a.smooth
        );
    }
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= MAX_FPS) {
        bail!(
            "--fps {}: more than 0 and at most {MAX_FPS} frames per second",
            a.fps
        );
    }
    let targets = retarget::Targets::load(&a.targets)?;
    let arr = NpyArray::read(&a.verts)?;
    arr.expect_shape(&a.verts, &[None, Some(targets.n_verts()), Some(3)])?;
    let verts = arr
        .to_f32()
        .with_context(|| format!("{}: vertices must be numbers", a.verts.display()))?;
    let solved = retarget::Solver::new(&targets, a.smooth)
        .solve_sequence(&targets, &verts, a.fps)
        .with_context(|| a.verts.display().to_string())?;
    let written = retarget::write_outputs(&solved, &targets, &a.out)?;
    println!(
        "{} frames onto {} blendshapes{}: fit RMS error {:.3e} (worst frame {:.3e}) in the vertices' units",
        solved.frames,
        solved.names.len(),
        if solved.has_arkit_names() {
            " (ARKit names)"
        } else {
            ""
        },
        solved.rms_error,
        solved.max_frame_error
    );
    let w: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", w.join(", "));
    Ok(())
}
