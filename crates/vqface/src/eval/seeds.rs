//! Rows over training seeds (`eval --table1 --seeds N`, Table 2's `--stage2-seeds`): which
//! seeds are added, each seed's rows, and the mean ± std rows.

use super::table2::Column;
use super::*;

/// The seeds `--seeds N` adds after a model's own, in this order (the seed studies of
/// `tools/seed_study.sh` use the first two beside the default 42, so their runs are reused).
pub const EXTRA_SEEDS: [u64; 9] = [7, 11, 13, 17, 19, 23, 29, 31, 37];

/// At most this many seeds per model: the own one and [`EXTRA_SEEDS`].
pub const MAX_SEEDS: usize = EXTRA_SEEDS.len() + 1;

/// The seeds of `n` trainings of a model whose own seed is `own`: `own`, then the first
/// `n − 1` of [`EXTRA_SEEDS`] other than it.
pub fn seeds_from(own: u64, n: usize) -> Vec<u64> {
    let extra = EXTRA_SEEDS.into_iter().filter(|&s| s != own);
    std::iter::once(own).chain(extra).take(n).collect()
}

/// The own seed of a baseline's rows: its recipe's (every stage's default).
pub(super) fn baseline_own_seed() -> u64 {
    vqvae2::trainer::TrainConfig::default().seed
}

/// The mean row of `rows` (one per seed, in the order of `seeds`) under `key`: each metric's
/// mean, its sample standard deviation (n − 1) in `spread`; a metric missing under one seed
/// is missing.
pub(super) fn spread_row(key: RowKey, rows: &[Row], seeds: &[u64]) -> Row {
    let n = rows.len() as f64;
    let values = |get: Column| -> Option<Vec<f64>> { rows.iter().map(get).collect() };
    let mean = |get: Column| values(get).map(|v| v.iter().sum::<f64>() / n);
    let std = |get: Column| {
        let (v, m) = (values(get)?, mean(get)?);
        (v.len() > 1).then(|| (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt())
    };
    let columns: [Column; 6] = [
        |r| r.mve,
        |r| r.lve,
        |r| r.fdd,
        |r| r.mee,
        |r| r.ce,
        |r| r.diversity,
    ];
    let [mve, lve, fdd, mee, ce, diversity] = columns.map(mean);
    let [s_mve, s_lve, s_fdd, s_mee, s_ce, s_div] = columns.map(std);
    Row {
        model: key.label(),
        key: Some(key),
        source: format!("{}; mean ± std over seeds {seeds:?}", rows[0].source),
        mve,
        lve,
        fdd,
        mee,
        ce,
        diversity,
        fdd_variant: rows[0].fdd_variant.clone(),
        fdd_sequence: mean(|r| r.fdd_sequence),
        note: rows[0].note.clone(),
        speed: None,
        spread: Some(Spread {
            seeds: seeds.to_vec(),
            mve: s_mve,
            lve: s_lve,
            fdd: s_fdd,
            mee: s_mee,
            ce: s_ce,
            diversity: s_div,
        }),
    }
}

/// The mean ± std rows of every model row measured under more than one seed: for each row of
/// the own seed, its seed rows of the same source and part (vqface's `Stage2`, a baseline's
/// `Training`), when there is one for each of the model's seeds.
pub(super) fn mean_rows(rows: &[Row], vqface_seeds: &[u64], baseline_seeds: &[u64]) -> Vec<Row> {
    let mut out = Vec::new();
    for own in rows
        .iter()
        .filter_map(|r| r.key.filter(|k| k.seeds == Seeds::Own))
    {
        let (seeds, seeded): (&[u64], fn(u64) -> Seeds) = match own.source {
            RowSource::Vqface(_) => (vqface_seeds, Seeds::Stage2),
            RowSource::Baseline(..) | RowSource::BaselineOwnTerms(..) => {
                (baseline_seeds, Seeds::Training)
            }
            RowSource::Stage1 | RowSource::MeanFace => continue,
        };
        if seeds.len() < 2 {
            continue;
        }
        let found: Option<Vec<Row>> = std::iter::once(find(rows, own).cloned())
            .chain((seeds[1..].iter()).map(|&s| {
                let key = RowKey {
                    seeds: seeded(s),
                    ..own
                };
                find(rows, key).cloned()
            }))
            .collect();
        if let Some(found) = found {
            let key = RowKey {
                seeds: Seeds::MeanOf(seeds.len()),
                ..own
            };
            out.push(spread_row(key, &found, seeds));
        }
    }
    out
}

/// The vqface rows of `dir`'s stage 2 retrained from `seed` on its stage 1 (every part;
/// trained into `DIR-s2seedN` first if missing, [`stage2_seed_run`]), labelled by the seed.
pub(super) fn stage2_seed_rows(dir: &Path, seed: u64, a: &EvalOptions) -> Result<Vec<Row>> {
    let seed_dir = super::table2::stage2_seed_run(dir, seed, a.quiet)?;
    let m = measure(&seed_dir, a, false, false)?;
    let rows: Vec<Row> = (m.rows.into_iter())
        .filter_map(|mut row| {
            let key = row.key?;
            let RowSource::Vqface(_) = key.source else {
                return None;
            };
            let seeded = RowKey {
                seeds: Seeds::Stage2(seed),
                ..key
            };
            row.model = seeded.label();
            row.key = Some(seeded);
            Some(row)
        })
        .collect();
    if rows.is_empty() {
        bail!("{}: no vqface rows measured", seed_dir.display());
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(key: RowKey, mve: f64, mee: Option<f64>) -> Row {
        Row {
            mve: Some(mve),
            lve: Some(2.0 * mve),
            mee,
            ..super::super::rows::blank(key)
        }
    }

    #[test]
    fn seeds_start_with_the_own_one_and_skip_it_later() {
        assert_eq!(seeds_from(42, 3), [42, 7, 11]);
        assert_eq!(seeds_from(7, 3), [7, 11, 13]);
        assert_eq!(seeds_from(42, 1), [42]);
        assert_eq!(seeds_from(42, MAX_SEEDS).len(), MAX_SEEDS);
    }

    /// Mean and sample std against hand values; a seed row missing leaves no mean row; a
    /// metric missing under one seed is missing in the mean.
    #[test]
    fn mean_rows_hold_the_mean_and_the_sample_std() {
        let ff = RowSource::Baseline(BaselineKind::FaceFormer, Space::Vertices);
        let vq = RowSource::Vqface(Variant::Full);
        let at = |source, seeds| RowKey {
            seeds,
            ..RowKey::test(source)
        };
        let rows = vec![
            row(at(vq, Seeds::Own), 1.0, Some(1.0)),
            row(at(vq, Seeds::Stage2(7)), 2.0, Some(2.0)),
            row(at(vq, Seeds::Stage2(11)), 6.0, None),
            row(at(ff, Seeds::Own), 4.0, None),
            row(at(ff, Seeds::Training(7)), 8.0, None),
            row(RowKey::test(RowSource::MeanFace), 9.0, None),
        ];
        let means = mean_rows(&rows, &[42, 7, 11], &[42, 7]);
        assert_eq!(means.len(), 2, "vqface and FaceFormer; not the mean face");
        let m = &means[0];
        assert_eq!(m.model, "vqface, full, mean of 3 stage-2 seeds");
        assert_eq!(m.mve, Some(3.0));
        assert_eq!(m.lve, Some(6.0));
        let s = m.spread.as_ref().unwrap();
        // Deviations −2, −1, 3: sum of squares 14 over n − 1 = 2.
        assert!((s.mve.unwrap() - 7f64.sqrt()).abs() < 1e-12);
        assert!((s.lve.unwrap() - 2.0 * 7f64.sqrt()).abs() < 1e-12);
        assert_eq!((m.mee, s.mee), (None, None));
        assert_eq!(s.seeds, [42, 7, 11]);
        let f = &means[1];
        assert_eq!(f.model, "FaceFormer, vertex space, mean of 2 seeds");
        assert_eq!(f.mve, Some(6.0));
        assert!((f.spread.as_ref().unwrap().mve.unwrap() - 8f64.sqrt()).abs() < 1e-12);
        // FaceFormer under three seeds, one not measured: no mean row for it.
        assert_eq!(mean_rows(&rows, &[42, 7, 11], &[42, 7, 11]).len(), 1);
        assert!(mean_rows(&rows, &[42], &[42]).is_empty());
    }
}
