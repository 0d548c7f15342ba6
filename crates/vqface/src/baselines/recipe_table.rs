//! A baseline's training recipe item by item beside the reference's (BASELINES.md, transcribed
//! in `reference_recipes.json`): what `train --model NAME --show-recipe` prints and
//! docs/baselines.md shows for `paper`. A difference is marked; at `paper` every difference
//! must be a documented deviation (a test).

use super::*;

/// BASELINES.md's recipes, item by item (and the documented deviations).
const REFERENCE: &str = include_str!("reference_recipes.json");

/// [`REFERENCE`], parsed once.
fn reference() -> &'static serde_json::Value {
    static PARSED: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    PARSED.get_or_init(|| {
        serde_json::from_str(REFERENCE).expect("reference_recipes.json is JSON (a test reads it)")
    })
}

/// One item of a stage's recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct RecipeRow {
    /// `stage1` (a two-stage model's motion prior) or `stage2` (the model).
    pub stage: &'static str,
    pub item: &'static str,
    /// The reference's value (`None`: BASELINES.md does not say).
    pub reference: Option<String>,
    pub ours: String,
    /// Why ours differs on purpose, when it does.
    pub deviation: Option<String>,
}

impl RecipeRow {
    /// Ours is not the reference's (a note such as "(PyTorch default)" aside).
    pub fn differs(&self) -> bool {
        let bare = |s: &str| s.split(" (").next().unwrap_or(s).trim().to_string();
        self.reference
            .as_deref()
            .is_some_and(|r| bare(r) != self.ours)
    }
}

/// The items of one stage's `TrainConfig` (with the crop length of `quick`'s batches).
fn items(t: &TrainConfig, crop: Option<usize>) -> Vec<(&'static str, String)> {
    let schedule = match t.lr_schedule {
        LrSchedule::Constant => "constant".to_string(),
        LrSchedule::Step { every, gamma } => format!("×{gamma} every {every} epochs"),
        LrSchedule::Noam => format!("Noam, warmup {}", t.warmup),
    };
    let batch = match (t.batch_size, crop) {
        (1, None) => "1 clip".to_string(),
        (b, None) => format!("{b} clips"),
        (b, Some(c)) => format!("{b} crops of ≤ {c} frames"),
    };
    let selection = match t.patience {
        Some(p) => format!("early stopping, patience {p}; last epoch"),
        None => "last epoch".to_string(),
    };
    let optimiser = if t.weight_decay.is_some() {
        "AdamW"
    } else {
        "Adam"
    };
    vec![
        ("optimiser", optimiser.to_string()),
        ("learning rate", format!("{:e}", t.lr_init)),
        ("betas", format!("{}, {}", t.betas[0], t.betas[1])),
        ("eps", format!("{:e}", t.eps)),
        ("weight decay", format!("{}", t.weight_decay.unwrap_or(0.0))),
        ("schedule", schedule),
        ("epochs", t.epochs.to_string()),
        ("batch", batch),
        ("selection", selection),
        ("seed", t.seed.to_string()),
    ]
}

/// `kind`'s recipe at `preset` (in `space`) beside the reference's, stage by stage.
pub fn recipe_table(kind: BaselineKind, preset: Preset, space: Space) -> Vec<RecipeRow> {
    let refs = reference();
    let name = kind.trained_as().to_string();
    let r = recipe(kind, preset, space);
    let stages = [("stage1", r.stage1.as_ref()), ("stage2", Some(&r.stage2))];
    let mut rows = Vec::new();
    for (stage, t) in stages {
        let Some(t) = t else { continue };
        for (item, ours) in items(t, r.crop) {
            let reference = refs[&name][stage][item].as_str().map(str::to_string);
            let deviation = refs["deviations"][&name][format!("{stage}.{item}")]
                .as_str()
                .map(str::to_string);
            rows.push(RecipeRow {
                stage,
                item,
                reference,
                ours,
                deviation,
            });
        }
    }
    rows
}

/// The table as Markdown: each difference marked **≠**, with its reason when documented.
pub fn recipe_markdown(kind: BaselineKind, preset: Preset, space: Space) -> String {
    let reference = reference();
    let mut out = format!(
        "{} at `{preset}` against BASELINES.md {}\n\n| stage | item | reference | ours | |\n|---|---|---|---|---|\n",
        kind.display_name(),
        kind.section()
    );
    for row in recipe_table(kind, preset, space) {
        let section = reference[kind.trained_as().to_string()][row.stage]["section"]
            .as_str()
            .unwrap_or("");
        let mark = match (&row.deviation, row.differs()) {
            (Some(why), true) => format!("≠ {why}"),
            (None, true) => "**≠**".to_string(),
            _ => String::new(),
        };
        out += &format!(
            "| {} {section} | {} | {} | {} | {mark} |\n",
            row.stage,
            row.item,
            row.reference.as_deref().unwrap_or("–"),
            row.ours
        );
    }
    out
}

/// The markers of the generated tables in docs/baselines.md.
pub const DOCS_START: &str = "<!-- recipe tables: vqface::baselines::paper_recipes_markdown -->";
pub const DOCS_END: &str = "<!-- end of the recipe tables -->";

/// The `paper` tables of every baseline, as docs/baselines.md holds them.
pub fn paper_recipes_markdown() -> String {
    BaselineKind::ALL
        .iter()
        .filter(|k| k.trained_as() == **k)
        .map(|&k| recipe_markdown(k, Preset::Paper, k.reference_space()))
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At `paper` every item BASELINES.md states is ours, or a documented deviation; every
    /// item of the transcription is one the table compares.
    #[test]
    fn paper_recipes_are_the_references() {
        let refs = reference();
        for kind in BaselineKind::ALL
            .into_iter()
            .filter(|k| k.trained_as() == *k)
        {
            let rows = recipe_table(kind, Preset::Paper, kind.reference_space());
            for r in &rows {
                assert!(!r.differs() || r.deviation.is_some(), "{kind} {r:?}");
            }
            let stages = refs[kind.to_string()]
                .as_object()
                .expect("the model's recipes");
            for (stage, items) in stages {
                for (item, value) in items.as_object().unwrap() {
                    if item == "section" {
                        continue;
                    }
                    let row = rows.iter().find(|r| r.stage == stage && r.item == item);
                    assert!(
                        row.is_some_and(
                            |r| r.reference.as_ref() == value.as_str().map(String::from).as_ref()
                        ),
                        "{kind} {stage}.{item}"
                    );
                }
            }
        }
        // CodeTalker-ND is CodeTalker's training: its table is CodeTalker's.
        let nd = recipe_table(BaselineKind::CodeTalkerNd, Preset::Paper, Space::Vertices);
        let ct = recipe_table(BaselineKind::CodeTalker, Preset::Paper, Space::Vertices);
        assert_eq!(nd, ct);
        assert!(nd.iter().any(|r| r.reference.is_some()));
        // `quick` is not the reference's, and says so.
        let quick = recipe_markdown(BaselineKind::FaceFormer, Preset::Quick, Space::Vertices);
        assert!(
            quick.contains("| learning rate | 1e-4 | 1e-3 | **≠** |"),
            "{quick}"
        );
    }

    /// docs/baselines.md shows the tables this code makes.
    #[test]
    fn the_docs_hold_the_generated_recipe_tables() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/baselines.md");
        let docs = std::fs::read_to_string(path).unwrap();
        let (start, end) = (DOCS_START, DOCS_END);
        let block = docs
            .split_once(start)
            .and_then(|(_, rest)| rest.split_once(end))
            .map(|(b, _)| b.trim().to_string());
        let want = paper_recipes_markdown();
        assert_eq!(
            block.as_deref(),
            Some(want.trim()),
            "docs/baselines.md's recipe tables are stale: put this between the markers:\n{want}"
        );
    }
}
