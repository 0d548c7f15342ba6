use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use burn::tensor::Device;
use flame::npy::NpyArray;
use flame::{FRAME_DIM, FlameLayer, Regions, synthetic};
use vqface::assets::{ensure_parent, load_flame as load_model, read_shape};

#[derive(clap::Args)]
pub struct FlameArgs {
    /// FLAME model: generic_model.pkl or .npz (default: the synthetic head in data/).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Face parameters (T, 103) float32/float64: [expression 100 | jaw 3].
    #[arg(long)]
    params: PathBuf,
    /// Shape (300,) (zeros when absent).
    #[arg(long)]
    shape: Option<PathBuf>,
    /// Output vertices (T, V, 3) float32 .npy.
    #[arg(long)]
    out: PathBuf,
    /// Also write one OBJ per frame here.
    #[arg(long)]
    obj_dir: Option<PathBuf>,
}

pub fn run(a: FlameArgs) -> Result<()> {
    let model = load_model(a.model.as_deref())?;
    let params = NpyArray::read(&a.params)?;
    params.expect_shape(&a.params, &[None, Some(FRAME_DIM)])?;
    let p = params
        .to_f32()
        .with_context(|| format!("{}: parameters must be numbers", a.params.display()))?;
    if let Some(i) = p.iter().position(|x| !x.is_finite()) {
        bail!("{}: non-finite value at element {i}", a.params.display());
    }
    if params.shape[0] == 0 {
        bail!(
            "{}: (0, {FRAME_DIM}): no frames; an empty sequence has nothing to decode",
            a.params.display()
        );
    }
    let shape = match &a.shape {
        Some(s) => read_shape(s, model.n_shape)?,
        None => Vec::new(),
    };
    let t = params.shape[0];
    let layer = FlameLayer::new(&model, &Device::flex());
    // Decode in chunks so long sequences stay in bounded memory.
    let chunk = 256;
    let mut verts = Vec::with_capacity(t * model.n_verts * 3);
    for c in p.chunks(chunk * FRAME_DIM) {
        verts.extend(
            layer
                .decode_sequence_host(c, &shape)
                .with_context(|| a.params.display().to_string())?,
        );
    }
    ensure_parent(&a.out)?;
    flame::mesh::write_vertex_sequence(&a.out, &verts, t, model.n_verts)?;
    eprintln!(
        "wrote {} ({t} frames × {} vertices)",
        a.out.display(),
        model.n_verts
    );
    if let Some(dir) = &a.obj_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let per = model.n_verts * 3;
        for (i, f) in verts.chunks(per).enumerate() {
            let p = dir.join(format!("frame_{i:05}.obj"));
            flame::mesh::write_obj(&p, f, &model.faces)
                .with_context(|| format!("writing {}", p.display()))?;
        }
        eprintln!("wrote {t} OBJ files to {}", dir.display());
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct SyntheticArgs {
    /// Output folder (the shipped copy lives in data/).
    #[arg(long, default_value = "data")]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn synthetic(a: SyntheticArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let head = synthetic::generate(a.seed);
    let stem = synthetic::STEM;
    let model_path = a.out.join(format!("{stem}.npz"));
    flame::save_npz(&head.model, &model_path)?;
    for (name, idx) in &head.regions.sets {
        let p = a.out.join(format!("{stem}_{name}.txt"));
        Regions::write_index_file(&p, idx).with_context(|| format!("writing {}", p.display()))?;
    }
    let demo = demo_sequence(100);
    let p = a.out.join(format!("{stem}_demo_params.npy"));
    NpyArray::from_f32(vec![100, FRAME_DIM], demo).write(&p)?;
    let obj = a.out.join(format!("{stem}_template.obj"));
    flame::mesh::write_obj(&obj, &head.model.v_template, &head.model.faces)?;
    eprintln!(
        "wrote the SYNTHETIC FLAME-layout head ({} vertices, {} faces) to {}",
        head.model.n_verts,
        head.model.faces.len(),
        a.out.display()
    );
    Ok(())
}

/// Four seconds of scripted motion: the jaw opening and closing at a syllable rate, with a
/// smile, a brow raise and a blink — enough to see every part move.
pub fn demo_sequence(t: usize) -> Vec<f32> {
    let mut p = vec![0.0f32; t * FRAME_DIM];
    for i in 0..t {
        let s = i as f32 / 25.0;
        let f = &mut p[i * FRAME_DIM..(i + 1) * FRAME_DIM];
        f[100] = 0.12 * (0.5 - 0.5 * (2.0 * std::f32::consts::PI * 3.0 * s).cos());
        f[1] = 1.5 * (s / 4.0 * std::f32::consts::PI).sin().max(0.0);
        f[5] = if (1.0..2.0).contains(&s) { 1.0 } else { 0.0 };
        let blink = (-((s - 2.5) * 12.0).powi(2)).exp();
        f[7] = blink;
        f[8] = blink;
    }
    p
}
