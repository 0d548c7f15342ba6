//! Markdown, JSON and text output of the tables and of the lip-sync summary.

use super::*;

/// A fixed-width text table: a title line, a header and rows of cells joined by one space,
/// each cell right-aligned to its column's width, or left-aligned where the width is negative.
pub(super) struct TextTable {
    pub(super) out: String,
    pub(super) widths: Vec<isize>,
}

impl TextTable {
    pub(super) fn new(title: &str, columns: &[(&str, isize)]) -> Self {
        let mut t = Self {
            out: format!("{title}\n"),
            widths: columns.iter().map(|c| c.1).collect(),
        };
        t.row(columns.iter().map(|c| c.0.to_string()));
        t
    }

    pub(super) fn row(&mut self, cells: impl IntoIterator<Item = String>) {
        let line: Vec<String> = cells
            .into_iter()
            .zip(&self.widths)
            .map(|(c, &w)| match w.unsigned_abs() {
                n if w < 0 => format!("{c:<n$}"),
                n => format!("{c:>n$}"),
            })
            .collect();
        self.out.push_str(&line.join(" "));
        self.out.push('\n');
    }
}

/// The lip-sync and codebook summary as a text table.
pub fn sync_text(m: &Measured) -> String {
    let mut sync = TextTable::new(
        "\nLip sync (jaw opening vs ground truth, per clip, averaged) and jaw yaw/roll motion",
        &[
            ("part", -8),
            ("source", -24),
            ("clips", 6),
            ("correlation", 11),
            ("r ≥ 0.8", 9),
            ("amplitude", 10),
            ("yaw/roll std", 13),
            ("GT yaw/roll", 10),
        ],
    );
    for s in &m.sync {
        sync.row([
            s.part.to_string(),
            s.source.clone(),
            s.clips.to_string(),
            format!("{:.3}", s.jaw_correlation),
            format!("{:.0}%", 100.0 * s.correlated_share),
            format!("{:.3}", s.jaw_amplitude),
            format!("{:.2e}", s.jaw_side_std),
            format!("{:.2e}", s.ground_truth_side_std),
        ]);
    }
    let mut codes = TextTable::new(
        "\nCodebooks (stage 1 on the ground truth; stage 2's nearest codes and τ sampling)",
        &[
            ("part", -8),
            ("level", -7),
            ("codes", 6),
            ("s1 perplex.", 12),
            ("s1 used", 12),
            ("s2 used", 12),
            ("median gap", 11),
            ("τ", 6),
            ("P(nearest)", 14),
        ],
    );
    for c in &m.codes {
        codes.row([
            c.part.to_string(),
            c.level.clone(),
            c.codes.to_string(),
            format!("{:.1}", c.stage1_perplexity),
            c.stage1_used.to_string(),
            c.stage2_used.to_string(),
            format!("{:.4}", c.median_gap),
            c.tau.to_string(),
            format!("{:.3}", c.nearest_probability),
        ]);
    }
    sync.out + &codes.out
}

pub(super) fn cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4e}")).unwrap_or_else(|| "–".into())
}

/// A row's MVE, LVE, FDD, MEE, CE and Diversity cells; a mean row's as `mean ± std`.
pub(super) fn metric_cells(r: &Row) -> [String; 6] {
    let values = [r.mve, r.lve, r.fdd, r.mee, r.ce, r.diversity];
    let spread = r
        .spread
        .as_ref()
        .map(|s| [s.mve, s.lve, s.fdd, s.mee, s.ce, s.diversity]);
    std::array::from_fn(|i| match (values[i], spread.and_then(|s| s[i])) {
        (Some(m), Some(sd)) => format!("{m:.3e} ± {sd:.1e}"),
        (v, _) => cell(v),
    })
}

pub(super) fn markdown(title: &str, rows: &[Row]) -> String {
    let mut s = format!(
        "## {title}\n\nSI units: MVE and Diversity in m; LVE, MEE and CE in m²; FDD in m when \
         pooled (the paper's code), in m² when per sequence (CodeTalker/ProbTalk3D): each row \
         names its variant, and measured rows give the per-sequence value too. Measured rows on \
         a SYNTHETIC corpus are not comparable with published 3DMEAD numbers. Speed (this \
         machine): real-time factor of generating 10 s of speech without / with the speech \
         encoder, and training minutes. A row \"mean of K seeds\" gives each metric as mean ± \
         sample std (n − 1) over the seeds its source names; each seed's row is in the JSON.\n\n\
         | model | MVE | LVE | FDD | FDD variant | FDD (sequence) | MEE | CE | Diversity | speed: RTF / with speech / train min | source |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let note = r
            .note
            .as_deref()
            .map(|n| format!(" — {n}"))
            .unwrap_or_default();
        let [mve, lve, fdd, mee, ce, diversity] = metric_cells(r);
        s.push_str(&format!(
            "| {} | {mve} | {lve} | {fdd} | {} | {} | {mee} | {ce} | {diversity} | {} | {}{} |\n",
            r.model,
            r.fdd_variant,
            cell(r.fdd_sequence),
            speed_cell(r.speed),
            r.source,
            note
        ));
    }
    s
}

/// `RTF / RTF with speech / training minutes`, `–` where not measured.
pub(super) fn speed_cell(s: Option<Speed>) -> String {
    match s {
        None => "–".into(),
        Some(s) => format!(
            "{:.4} / {:.4} / {}",
            s.rtf,
            s.rtf_with_speech,
            s.train_minutes
                .map(|m| format!("{m:.1}"))
                .unwrap_or_else(|| "–".into())
        ),
    }
}

/// A table as fixed-width text.
pub fn table_text(title: &str, rows: &[Row]) -> String {
    let mut t = TextTable::new(
        &format!("{title}  (SI: m, m²; FDD: pooled in m or sequence in m², as each row says)"),
        &[
            ("model", -34),
            ("MVE", 11),
            ("LVE", 11),
            ("FDD", 11),
            ("FDD var", 8),
            ("MEE", 11),
            ("CE", 11),
            ("Diversity", 11),
            ("RTF/+speech/train min", 22),
            // Two spaces before the source, as a left-aligned cell after an empty one.
            ("", 0),
            ("source", 0),
        ],
    );
    for r in rows {
        let [mve, lve, fdd, mee, ce, diversity] = metric_cells(r);
        t.row([
            r.model.clone(),
            mve,
            lve,
            fdd,
            r.fdd_variant.clone(),
            mee,
            ce,
            diversity,
            speed_cell(r.speed),
            String::new(),
            r.source.clone(),
        ]);
    }
    t.out
}

pub(super) fn write_outputs(dir: &Path, stem: &str, title: &str, rows: &[Row]) -> Result<()> {
    crate::assets::write_file(
        &dir.join(format!("{stem}.md")),
        markdown(title, rows).as_bytes(),
    )?;
    crate::assets::write_file(
        &dir.join(format!("{stem}.json")),
        &serde_json::to_vec_pretty(rows)?,
    )?;
    eprintln!(
        "wrote {} and {}",
        dir.join(format!("{stem}.md")).display(),
        dir.join(format!("{stem}.json")).display()
    );
    Ok(())
}

#[cfg(test)]
mod text_table_tests {
    use super::*;

    #[test]
    fn a_mean_row_prints_mean_and_std_and_others_their_value() {
        let mut r = published_table1().remove(0);
        r.mve = Some(4.0e-4);
        r.mee = None;
        assert_eq!(metric_cells(&r)[0], "4.0000e-4");
        r.spread = Some(Spread {
            seeds: vec![42, 7],
            mve: Some(1.24e-5),
            lve: None,
            fdd: None,
            mee: Some(1.0),
            ce: None,
            diversity: None,
        });
        let c = metric_cells(&r);
        assert_eq!(c[0], "4.000e-4 ± 1.2e-5");
        assert_eq!(c[1], cell(r.lve), "no std: the value alone");
        assert_eq!(c[3], "–", "no mean: nothing");
    }

    #[test]
    fn cells_align_to_their_column_and_a_long_one_pushes_the_row_on() {
        let mut t = TextTable::new("T", &[("name", -6), ("value", 7), ("", 0), ("note", 0)]);
        t.row(["ab".to_string(), "1.5".into(), String::new(), "x".into()]);
        t.row([
            "abcdefgh".to_string(),
            "22".into(),
            String::new(),
            "y".into(),
        ]);
        assert_eq!(
            t.out,
            "T\nname     value  note\nab         1.5  x\nabcdefgh      22  y\n"
        );
    }
}
