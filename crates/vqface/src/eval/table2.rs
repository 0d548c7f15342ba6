//! Table 2: the four variants measured alike, over more stage-2 seeds, with the published
//! order checked.

use super::*;

/// One metric column of a [`Row`].
pub(super) type Column = fn(&Row) -> Option<f64>;

/// The metrics on which the paper's Table 2 has the full model best.
pub(super) const ORDER_METRICS: [(&str, Column); 3] =
    [("MVE", |r| r.mve), ("MEE", |r| r.mee), ("CE", |r| r.ce)];

/// `DIR-SUFFIX` beside `dir` (a variant's or a seed's run next to the run it comes from).
pub(super) fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.with_file_name(format!("{name}-{suffix}"))
}

/// The paper's Table 2 order, checked on measured rows of the test part: the full model best
/// on MVE, MEE and CE; removing `s, t` hurts more than removing `Q_top`; and (ours) the
/// variant without `s, t` beats the mean face, i.e. the codes carry the speech.
pub(super) fn table2_order(rows: &[Row]) -> String {
    order_of(|source| find(rows, RowKey::test(source)))
}

/// The order checks of [`table2_order`] on the rows `row` gives for each source.
fn order_of<'a>(row: impl Fn(RowSource) -> Option<&'a Row>) -> String {
    let vqface = |v| row(RowSource::Vqface(v));
    let variants: Vec<(Variant, &Row)> = Variant::ALL
        .iter()
        .filter_map(|&v| vqface(v).map(|r| (v, r)))
        .collect();
    let mut lines = Vec::new();
    let yes = |b: bool| if b { "yes" } else { "**no**" };
    for (metric, get) in ORDER_METRICS {
        let best = variants
            .iter()
            .filter_map(|(variant, r)| get(r).map(|v| (v, *variant)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((v, variant)) = best {
            let who = RowKey::test(RowSource::Vqface(variant)).label();
            lines.push(format!(
                "- full model best on {metric}: {} (best: {who}, {v:.4e})",
                yes(variant == Variant::Full)
            ));
        }
    }
    if let (Some(st), Some(qt)) = (vqface(Variant::NoSt), vqface(Variant::NoQtop))
        && let (Some(a), Some(b)) = (st.mve, qt.mve)
    {
        lines.push(format!(
            "- removing s,t hurts more than removing Q_top (MVE {a:.4e} vs {b:.4e}): {}",
            yes(a > b)
        ));
    }
    if let (Some(st), Some(mf)) = (vqface(Variant::NoSt), row(RowSource::MeanFace))
        && let (Some(a), Some(b), Some(la), Some(lb)) = (st.mve, mf.mve, st.lve, mf.lve)
    {
        lines.push(format!(
            "- without s,t beats the mean face (MVE {a:.4e} vs {b:.4e}, LVE {la:.4e} vs {lb:.4e}): {}",
            yes(a < b && la < lb)
        ));
    }
    if lines.is_empty() {
        "not enough measured variants to check the order".into()
    } else {
        lines.join("\n")
    }
}

/// What `table2` measured and wrote.
pub struct Table2 {
    pub rows: Vec<Row>,
    /// Whether the published order holds, in words.
    pub order: String,
    /// With more stage-2 seeds: the order on the seeds' means, and how often it held.
    pub seeds_order: Option<String>,
}

/// Table 2: the four variants of `run`'s configuration (given in `variant_runs`, or trained
/// beside `run` as `RUN-VARIANT`), measured alike; writes `table2.md/json` into `run`.
///
/// With `stage2_seeds`, each variant's stage 2 is also retrained from each of those seeds on
/// the variant's own stage 1 (into `VARIANT_RUN-s2seedN`, kept for the next call) and measured
/// alike: on this corpus the variants' differences in MVE are of the size one stage-2 seed
/// moves them, so a one-seed table can order them either way (README "Table 2 on the
/// default"). The table then also has each seed's row and the means, and the order is checked
/// on the means and seed by seed.
pub fn table2(
    run: &Path,
    variant_runs: &[PathBuf],
    stage2_seeds: &[u64],
    a: &EvalOptions,
) -> Result<Table2> {
    a.check()?;
    let base = RunConfig::read(&run.join("run.json"))?;
    let mut runs: Vec<(Variant, PathBuf)> = Vec::new();
    for r in variant_runs {
        let c = RunConfig::read(&r.join("run.json"))?;
        runs.push((c.stage1.variant, r.clone()));
    }
    if !runs.iter().any(|(v, _)| *v == base.stage1.variant) {
        runs.push((base.stage1.variant, run.to_path_buf()));
    }
    for v in Variant::ALL {
        if runs.iter().any(|(rv, _)| *rv == v) {
            continue;
        }
        let dir = sibling(run, v.name());
        if !vqvae2::train::RunDir::new(dir.join("stage2"))
            .last_model()
            .exists()
        {
            eprintln!(
                "table 2: training variant {} into {}",
                v.name(),
                dir.display()
            );
            let mut cfg = base.clone();
            cfg.stage1 = cfg.stage1.with_variant(v);
            std::fs::create_dir_all(&dir)?;
            crate::run::mark_derived(&dir, run, &format!("Table 2 variant {}", v.name()))?;
            let cfg_path = dir.join("requested.json");
            crate::assets::write_file(&cfg_path, &serde_json::to_vec_pretty(&cfg)?)?;
            crate::train::train(&crate::train::TrainRequest::from_config(
                &cfg_path, &dir, a.quiet,
            ))?;
        }
        runs.push((v, dir));
    }
    runs.sort_by_key(|(v, _)| Variant::ALL.iter().position(|x| x == v));
    let mut rows = published_table2();
    let mut measured = Vec::new();
    for (v, r) in &runs {
        // The base run also gives the mean face, the reference the order check needs.
        let m = measure(r, a, *v == base.stage1.variant, false)?;
        measured.extend(m.rows.iter().cloned());
        rows.extend(m.rows);
    }
    let seeds_order = if stage2_seeds.is_empty() {
        None
    } else {
        let (seed_rows, text) = over_seeds(&runs, &measured, base.train2.seed, stage2_seeds, a)?;
        rows.extend(seed_rows);
        Some(text)
    };
    let title = "Table 2 (ablations)";
    write_outputs(run, "table2", title, &rows)?;
    let order = table2_order(&measured);
    let md = run.join("table2.md");
    let mut text = std::fs::read_to_string(&md).unwrap_or_default();
    text.push_str(&format!(
        "\n## Does the published order hold here?\n\n{order}\n"
    ));
    if let Some(s) = &seeds_order {
        text.push_str(&format!("\n{s}\n"));
    }
    crate::assets::write_file(&md, text.as_bytes())?;
    Ok(Table2 {
        rows,
        order,
        seeds_order,
    })
}

/// Table 2's variants over more stage-2 seeds (see [`table2`]): each seed's test row
/// (`vqface, VARIANT, stage-2 seed N`) and the means over all seeds including the runs' own
/// (`vqface, VARIANT, mean of K stage-2 seeds`), and the order checks in words.
pub(super) fn over_seeds(
    runs: &[(Variant, PathBuf)],
    measured: &[Row],
    own_seed: u64,
    seeds: &[u64],
    a: &EvalOptions,
) -> Result<(Vec<Row>, String)> {
    let mut all_seeds = vec![own_seed];
    for s in seeds {
        if !all_seeds.contains(s) {
            all_seeds.push(*s);
        }
    }
    // Per variant, its test row under every seed, the runs' own seed first.
    let mut out = Vec::new();
    let mut per_variant: Vec<(Variant, Vec<Row>)> = Vec::new();
    for (v, dir) in runs {
        let rows = seed_rows(*v, dir, measured, &all_seeds, a)?;
        out.extend(rows[1..].iter().cloned());
        per_variant.push((*v, rows));
    }
    let k = all_seeds.len();
    let means: Vec<(Variant, Row)> = (per_variant.iter())
        .map(|(v, rows)| (*v, mean_row(*v, rows, &all_seeds)))
        .collect();
    out.extend(means.iter().map(|(_, r)| r.clone()));
    // The order check on the means, beside the measured mean face.
    let on_means = order_of(|source| match source {
        RowSource::Vqface(v) => means.iter().find(|(m, _)| *m == v).map(|(_, r)| r),
        other => find(measured, RowKey::test(other)),
    });
    let mut text = format!(
        "## Over {k} stage-2 seeds {all_seeds:?} (each variant's own stage 1)\n\nOn the means:\n{on_means}\n"
    );
    // Seed by seed: where the full model is lowest.
    for (metric, get) in ORDER_METRICS {
        let wins = (0..k)
            .filter(|&j| {
                let vals: Vec<(Variant, f64)> = per_variant
                    .iter()
                    .filter_map(|(v, rows)| get(&rows[j]).map(|x| (*v, x)))
                    .collect();
                vals.iter()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .is_some_and(|(v, _)| *v == Variant::Full)
            })
            .count();
        text.push_str(&format!(
            "- full model lowest on {metric} under {wins} of {k} seeds\n"
        ));
    }
    Ok((out, text))
}

/// Variant `v`'s test row under each of `seeds`: the run's own (from `measured`), then stage
/// 2 retrained from each further seed on the variant's stage 1 and measured alike.
fn seed_rows(
    v: Variant,
    dir: &Path,
    measured: &[Row],
    seeds: &[u64],
    a: &EvalOptions,
) -> Result<Vec<Row>> {
    let key = RowKey::test(RowSource::Vqface(v));
    let name = key.label();
    let own = find(measured, key)
        .cloned()
        .with_context(|| format!("{}: no test row {name}", dir.display()))?;
    let mut rows = vec![own];
    for &seed in &seeds[1..] {
        let seeded = RowKey {
            seeds: Seeds::Stage2(seed),
            ..key
        };
        let m = super::seeds::stage2_seed_rows(dir, seed, a)?;
        let row = find(&m, seeded)
            .cloned()
            .with_context(|| format!("{}: no test row {}", dir.display(), seeded.label()))?;
        rows.push(row);
    }
    Ok(rows)
}

/// The mean of variant `v`'s rows over `seeds` (a metric missing under one seed is missing).
fn mean_row(v: Variant, rows: &[Row], seeds: &[u64]) -> Row {
    let key = RowKey {
        seeds: Seeds::MeanOf(seeds.len()),
        ..RowKey::test(RowSource::Vqface(v))
    };
    super::seeds::spread_row(key, rows, seeds)
}

/// The run `dir` with its stage 2 retrained from `seed` on its stage 1: a sibling
/// `DIR-s2seedN` holding a copy of the stage-1 checkpoint, the text cache and `run.json` with
/// `train2.seed` set; trained when its stage 2 is not there yet.
pub(super) fn stage2_seed_run(dir: &Path, seed: u64, quiet: bool) -> Result<PathBuf> {
    let out = sibling(dir, &format!("s2seed{seed}"));
    if vqvae2::train::RunDir::new(out.join("stage2"))
        .last_model()
        .exists()
    {
        return Ok(out);
    }
    let stage1 = dir.join("stage1");
    let copy = out.join("stage1");
    std::fs::create_dir_all(&copy).with_context(|| format!("creating {}", copy.display()))?;
    for e in std::fs::read_dir(&stage1).with_context(|| format!("reading {}", stage1.display()))? {
        let e = e.with_context(|| format!("reading {}", stage1.display()))?;
        if e.file_type().is_ok_and(|t| t.is_file()) {
            std::fs::copy(e.path(), copy.join(e.file_name()))
                .with_context(|| format!("copying {}", e.path().display()))?;
        }
    }
    let cache = dir.join("text_cache.json");
    if cache.is_file() {
        std::fs::copy(&cache, out.join("text_cache.json"))
            .with_context(|| format!("copying {}", cache.display()))?;
    }
    crate::run::mark_derived(&out, dir, &format!("Table 2 stage-2 seed {seed}"))?;
    let mut cfg = RunConfig::read(&dir.join("run.json"))?;
    cfg.train2.seed = seed;
    crate::assets::write_file(&out.join("run.json"), &serde_json::to_vec_pretty(&cfg)?)?;
    if !quiet {
        eprintln!(
            "table 2: stage 2 of {} from seed {seed} into {}",
            dir.display(),
            out.display()
        );
    }
    // Resumed: stage 1 is there, and stage 2 trains on the run.json just written.
    let request = crate::train::TrainRequest {
        resume: Some(out.clone()),
        stage: crate::train::Stage::Two,
        quiet,
        ..Default::default()
    };
    crate::train::train(&request)?;
    Ok(out)
}
