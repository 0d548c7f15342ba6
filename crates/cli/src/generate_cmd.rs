//! `cli generate`: speech + a sentence about emotion → animated face.

use anyhow::Result;
use vqface::generate::GenerateRequest;

#[derive(clap::Args)]
pub struct GenerateArgs {
    #[command(flatten)]
    request: GenerateRequest,
}

pub fn run(a: GenerateArgs) -> Result<()> {
    let g = vqface::generate::generate(&a.request)?;
    let duration = g.frames as f64 / corpus::FPS as f64;
    println!(
        "{} frames ({duration:.2} s of audio), {} sample(s): generation {:.2} s = real-time factor {:.3} (total {:.1} s)",
        g.frames,
        g.samples,
        g.generation_s,
        g.generation_s / duration / g.samples as f64,
        g.total_s
    );
    let written: Vec<String> = g.written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", written.join(", "));
    Ok(())
}
