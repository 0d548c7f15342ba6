//! `cargo run --release -p fuzz -- [--seconds 1800] [--seed 0] [--out fuzz-findings]`: runs
//! every parser target for an equal share of the time and prints inputs tried per target.

fn main() -> anyhow::Result<()> {
    let mut seconds = 60u64;
    let mut seed = 0u64;
    let mut out = std::path::PathBuf::from("fuzz-findings");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || {
            args.next()
                .ok_or_else(|| anyhow::anyhow!("{a} needs a value"))
        };
        match a.as_str() {
            "--seconds" => seconds = value()?.parse()?,
            "--seed" => seed = value()?.parse()?,
            "--out" => out = value()?.into(),
            other => anyhow::bail!("unknown argument {other:?} (--seconds N, --seed S, --out DIR)"),
        }
    }
    let reports = fuzz::run_all(std::time::Duration::from_secs(seconds), seed, &out)?;
    let mut bad = 0;
    println!(
        "{:<16} {:>9} {:>9} {:>8}  hang",
        "target", "inputs", "accepted", "panics"
    );
    for r in &reports {
        println!(
            "{:<16} {:>9} {:>9} {:>8}  {}",
            r.name,
            r.inputs,
            r.accepted,
            r.panics.len(),
            r.hang
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "-".into())
        );
        bad += r.panics.len() + usize::from(r.hang.is_some());
    }
    if bad > 0 {
        anyhow::bail!("{bad} findings written to {}", out.display());
    }
    Ok(())
}
