//! The report of one run: its plots and `report.md` with the final numbers beside the paper's.

use std::fmt::Write as _;
use std::path::PathBuf;

use imagine_contract::metrics::{EpochRow, MetricsRow};

use crate::data::{Run, Source};
use crate::paper::{self, Ref};
use crate::plot::{self, Figure, Line, VLine};
use crate::stats;

/// Short names of the five generalisation types (supplementary "Focus on Generalization").
pub const TYPE_NAMES: [&str; 5] = [
    "attribute-object",
    "object identification",
    "predicate-category",
    "predicate-object",
    "predicate dynamics",
];

/// The same, short enough for the legend column.
const TYPE_LEGEND: [&str; 5] = [
    "attribute-object",
    "object ident.",
    "pred.-category",
    "pred.-object",
    "pred. dynamics",
];

/// The x-axis label every curve over training time uses.
pub const X_EPISODES: &str = "training episodes (count)";
/// y-axis label for success rates.
pub const Y_SR: &str = "success rate (fraction, mean over goals)";
/// y-axis label for I2C, the paper's count over the epoch's final states.
pub const Y_I2C: &str = "I2C (interactions in the epoch's final states)";

/// A plot that could not be drawn, and why.
#[derive(Debug, Clone)]
pub struct Skipped {
    /// The plot's file stem.
    pub name: String,
    /// The reason, for the report.
    pub reason: String,
}

/// Why a plot made of these columns has nothing to draw.
fn why_empty(run: &Run, cols: &[&str], source: Source) -> String {
    let table_has = |c: &str| match source {
        Source::Reward => run.reward.as_ref().is_some_and(|t| t.has(c)),
        Source::Epochs => run.epochs.has(c),
    };
    let file = source.shown();
    if source == Source::Reward && run.reward.is_none() {
        return format!("{file} is absent or empty");
    }
    let absent: Vec<&str> = cols.iter().copied().filter(|c| !table_has(c)).collect();
    if absent.len() == cols.len() {
        format!(
            "columns {} absent from {file} (a run from before they were added)",
            cols.join(", ")
        )
    } else {
        format!("columns {} have no values yet in {file}", cols.join(", "))
    }
}

fn onset_lines(run: &Run) -> Vec<VLine> {
    run.imagination_onset()
        .map(|(epoch, x)| VLine {
            x,
            label: format!("imagination on, ep. {}", fmt_int(epoch)),
            color: plotters::style::RGBColor(60, 60, 60),
        })
        .into_iter()
        .collect()
}

/// The figures of one run, and the ones that had to be skipped.
pub fn figures(run: &Run) -> (Vec<Figure>, Vec<Skipped>) {
    let mut figs = Vec::new();
    let mut skipped = Vec::new();
    let onset = onset_lines(run);
    let mut push = |fig: Figure, cols: &[&str], source: Source| {
        if fig.has_data() {
            figs.push(fig);
        } else {
            let reason = if fig.name == "reward_f1" && run.reward.is_none() {
                format!(
                    "{} is absent and {} has no reward_f1 or reward_f1_zs_test values",
                    Source::Reward.shown(),
                    EpochRow::FILE
                )
            } else {
                why_empty(run, cols, source)
            };
            skipped.push(Skipped {
                name: fig.name.clone(),
                reason,
            });
        }
    };

    let mut test = Line::new("SR test (64 goals)", run.series("sr_test"), plot::color(1));
    test.markers = true;
    push(
        Figure {
            name: "sr".into(),
            title: format!("Success rate — {}", run.name),
            x_label: X_EPISODES.into(),
            y_label: Y_SR.into(),
            lines: vec![
                Line::new(
                    "SR train (191 goals)",
                    run.series("sr_train"),
                    plot::color(0),
                ),
                test,
            ],
            vlines: onset.clone(),
            y_range: Some((0.0, 1.0)),
        },
        &["sr_train", "sr_test"],
        Source::Epochs,
    );

    let type_cols: Vec<String> = (1..=5).map(|k| format!("sr_test_type{k}")).collect();
    let lines = type_cols
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let mut l = Line::new(
                format!("Type {}: {}", k + 1, TYPE_LEGEND[k]),
                run.series(c),
                plot::color(k),
            );
            l.markers = true;
            l
        })
        .collect();
    let cols: Vec<&str> = type_cols.iter().map(|s| s.as_str()).collect();
    push(
        Figure {
            name: "sr_test_types".into(),
            title: format!("SR on test goals by generalisation type — {}", run.name),
            x_label: X_EPISODES.into(),
            y_label: Y_SR.into(),
            lines,
            vlines: onset.clone(),
            y_range: Some((0.0, 1.0)),
        },
        &cols,
        Source::Epochs,
    );

    push(
        Figure {
            name: "i2c".into(),
            title: format!("Interesting interaction count per epoch — {}", run.name),
            x_label: X_EPISODES.into(),
            y_label: Y_I2C.into(),
            lines: vec![
                Line::new("I2C train set", run.series("i2c_train"), plot::color(0)),
                Line::new("I2C test set", run.series("i2c_test"), plot::color(1)),
                Line::new("I2C extra set", run.series("i2c_extra"), plot::color(2)),
            ],
            vlines: onset.clone(),
            y_range: None,
        },
        &["i2c_train", "i2c_test", "i2c_extra"],
        Source::Epochs,
    );

    push(
        Figure {
            name: "goals".into(),
            title: format!("Known and imagined goals — {}", run.name),
            x_label: X_EPISODES.into(),
            y_label: "goals (count)".into(),
            lines: vec![
                Line::new(
                    "known (from the partner)",
                    run.series("known_goals"),
                    plot::color(0),
                ),
                Line::new("imagined", run.series("imagined_goals"), plot::color(1)),
                Line::new(
                    "imagined, in test set",
                    run.series("imagined_in_test"),
                    plot::color(2),
                ),
            ],
            vlines: onset.clone(),
            y_range: None,
        },
        &["known_goals", "imagined_goals", "imagined_in_test"],
        Source::Epochs,
    );

    let mut lines = vec![
        Line::new(
            "F1 train goals",
            run.reward_series("f1_train"),
            plot::color(0),
        ),
        Line::new(
            "F1 test goals",
            run.reward_series("f1_test"),
            plot::color(1),
        ),
    ];
    for k in 1..=5 {
        let mut l = Line::new(
            format!("F1 Type {k}"),
            run.reward_series(&format!("f1_type{k}")),
            plot::color(k + 1),
        );
        l.dashed = true;
        lines.push(l);
    }
    let mut zs = Line::new(
        "zero-shot F1 test",
        run.series("reward_f1_zs_test"),
        plot::color(8),
    );
    zs.markers = true;
    lines.push(zs);
    if run.reward.is_none() {
        // An older run without reward.csv still has the held-out F1 of each update.
        lines.push(Line::new(
            "F1 held-out (latest)",
            run.series("reward_f1"),
            plot::color(9),
        ));
    }
    push(
        Figure {
            name: "reward_f1".into(),
            title: format!("Reward function F1 — {}", run.name),
            x_label: X_EPISODES.into(),
            y_label: "F1 score (0–1)".into(),
            lines,
            vlines: onset.clone(),
            y_range: Some((0.0, 1.0)),
        },
        &["f1_train", "f1_test", "f1_type1…5"],
        Source::Reward,
    );

    let mut water = Line::new(
        "water touched target",
        run.series("adapt_water"),
        plot::color(0),
    );
    water.markers = true;
    let mut food = Line::new(
        "food touched target",
        run.series("adapt_food"),
        plot::color(5),
    );
    food.markers = true;
    push(
        Figure {
            name: "adaptation".into(),
            title: format!(
                "Behavioural adaptation on plant-growing goals — {}",
                run.name
            ),
            x_label: X_EPISODES.into(),
            y_label: "fraction of evaluation episodes".into(),
            lines: vec![water, food],
            vlines: onset,
            y_range: Some((0.0, 1.0)),
        },
        &["adapt_water", "adapt_food"],
        Source::Epochs,
    );
    (figs, skipped)
}

/// Draw a run's plots into `RUN_DIR/plots/` and write `RUN_DIR/report.md`; returns the
/// files written, in order.
pub fn write_run(run: &Run) -> Result<Vec<PathBuf>, String> {
    let (figs, skipped) = figures(run);
    let plots = run.dir.join("plots");
    let mut written = Vec::new();
    for f in &figs {
        for p in plot::write(f, &plots)? {
            println!("wrote {}", p.display());
            written.push(p);
        }
    }
    let md = markdown(run, &figs, &skipped);
    let path = run.dir.join("report.md");
    std::fs::write(&path, md).map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    println!("wrote {}", path.display());
    written.push(path);
    Ok(written)
}

/// A rate or score with three decimals.
pub fn fmt3(v: f64) -> String {
    format!("{v:.3}")
}

/// A count: an integer when it is one.
pub fn fmt_int(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v:.1}")
    }
}

fn at_epoch(v: Option<(f64, f64)>, fmt: fn(f64) -> String) -> String {
    match v {
        Some((x, e)) => format!("{} (epoch {})", fmt(x), fmt_int(e)),
        None => "not measured".to_string(),
    }
}

fn row(out: &mut String, quantity: &str, ours: String, r: &Ref) {
    let _ = writeln!(out, "| {quantity} | {ours} | {} | {} |", r.value, r.source);
}

fn absent(run: &Run, col: &str) -> String {
    if run.epochs.has(col) {
        "not measured".into()
    } else {
        format!("— (no column {col})")
    }
}

fn value_at(run: &Run, col: &str, fmt: fn(f64) -> String) -> String {
    match run.last_value(col) {
        Some(v) => at_epoch(Some(v), fmt),
        None => absent(run, col),
    }
}

fn reward_last(run: &Run, col: &str) -> String {
    let Some(t) = &run.reward else {
        return "— (no reward.csv)".into();
    };
    let Some(c) = t.col(col) else {
        return format!("— (no column {col} in reward.csv)");
    };
    match (0..c.len()).rev().find_map(|i| c[i].map(|v| (v, i))) {
        Some((v, i)) => {
            let upd = t
                .get("update", i)
                .map(fmt_int)
                .unwrap_or_else(|| (i + 1).to_string());
            let ep = t.get("episodes", i).map(fmt_int).unwrap_or_default();
            format!("{} (update {upd}, {ep} episodes)", fmt3(v))
        }
        None => "not measured".into(),
    }
}

fn median_of(run: &Run, col: &str, fmt: fn(f64) -> String) -> String {
    let Some(c) = run.epochs.col(col) else {
        return format!("— (no column {col})");
    };
    let xs: Vec<f64> = c.iter().flatten().copied().collect();
    match stats::median(&xs) {
        Some(m) => format!("{} (median of {} epochs)", fmt(m), xs.len()),
        None => "not measured".into(),
    }
}

fn fmt2(v: f64) -> String {
    format!("{v:.2}")
}

fn fmt1(v: f64) -> String {
    format!("{v:.1}")
}

/// The text of `report.md` for one run.
pub fn markdown(run: &Run, figs: &[Figure], skipped: &[Skipped]) -> String {
    let mut o = String::new();
    let last = run.last_row();
    let first_epoch = run.epoch_of(0);
    let last_epoch = run.epoch_of(last);
    let episodes = run.epochs.get("episodes", last).unwrap_or(f64::NAN);
    let _ = writeln!(o, "# Run report: {}\n", run.name);
    let _ = writeln!(
        o,
        "Run directory `{}`: epochs {}–{} ({} rows of {}), {} episodes{}.\n",
        run.dir.display(),
        fmt_int(first_epoch),
        fmt_int(last_epoch),
        run.epochs.rows,
        Source::Epochs.shown(),
        fmt_int(episodes),
        match run.reward.as_ref() {
            Some(t) => format!(
                ", {} reward-function updates in {}",
                t.rows,
                Source::Reward.shown()
            ),
            None => String::new(),
        }
    );
    if run.config.is_some() {
        let keys = [
            ("seed", "run.seed"),
            ("epochs", "run.epochs"),
            ("actors", "run.actors"),
            ("imagination onset", "imagination.onset"),
            ("imagination variant", "imagination.variant"),
            ("policy", "policy.arch"),
            ("reward function", "reward.arch"),
            ("partner availability", "social_partner.availability"),
            ("partner feedback", "social_partner.feedback"),
        ];
        let shown: Vec<String> = keys
            .iter()
            .filter_map(|(label, k)| run.config_value(k).map(|v| format!("{label} `{v}`")))
            .collect();
        if !shown.is_empty() {
            let _ = writeln!(o, "Configuration (config.toml): {}.\n", shown.join(", "));
        }
    }
    let onset = match run.imagination_onset() {
        Some((e, x)) => format!("epoch {} (after {} episodes)", fmt_int(e), fmt_int(x)),
        None if run.epochs.has("imagination_active") => "not active in this run".into(),
        None => "— (no column imagination_active)".into(),
    };

    let _ = writeln!(o, "## Final numbers beside the paper's\n");
    let _ = writeln!(
        o,
        "One run here; the paper's values are over 10 seeds (mean ± std unless stated).\n"
    );
    let _ = writeln!(o, "| quantity | this run | paper | where in the paper |");
    let _ = writeln!(o, "|---|---|---|---|");
    let sr_train = run
        .epochs
        .get("sr_train", last)
        .map(|v| format!("{} (epoch {})", fmt3(v), fmt_int(last_epoch)))
        .unwrap_or_else(|| value_at(run, "sr_train", fmt3));
    row(&mut o, "SR train, last epoch", sr_train, &paper::SR_TRAIN);
    row(
        &mut o,
        "SR test, last measured",
        value_at(run, "sr_test", fmt3),
        &paper::SR_TEST,
    );
    for (k, (name, reference)) in TYPE_NAMES.iter().zip(&paper::SR_TEST_TYPES).enumerate() {
        row(
            &mut o,
            &format!("SR test Type {} ({name})", k + 1),
            value_at(run, &format!("sr_test_type{}", k + 1), fmt3),
            reference,
        );
    }
    row(
        &mut o,
        "I2C train, last epoch",
        value_at(run, "i2c_train", fmt_int),
        &paper::I2C,
    );
    row(
        &mut o,
        "I2C test, last epoch",
        value_at(run, "i2c_test", fmt_int),
        &paper::I2C,
    );
    row(
        &mut o,
        "I2C extra, last epoch",
        value_at(run, "i2c_extra", fmt_int),
        &paper::I2C,
    );
    row(
        &mut o,
        "known goals",
        value_at(run, "known_goals", fmt_int),
        &paper::KNOWN_GOALS,
    );
    row(
        &mut o,
        "imagined goals",
        value_at(run, "imagined_goals", fmt_int),
        &paper::IMAGINED_GOALS,
    );
    row(
        &mut o,
        "imagined goals in the test set",
        value_at(run, "imagined_in_test", fmt_int),
        &paper::IMAGINED_IN_TEST,
    );
    row(
        &mut o,
        "coverage of the test set",
        value_at(run, "imagined_coverage", fmt3),
        &paper::COVERAGE,
    );
    row(
        &mut o,
        "precision of imagined goals",
        value_at(run, "imagined_precision", fmt3),
        &paper::PRECISION,
    );
    row(
        &mut o,
        "reward F1 train, last update",
        reward_last(run, "f1_train"),
        &paper::F1_TRAIN,
    );
    row(
        &mut o,
        "reward F1 test, last update",
        reward_last(run, "f1_test"),
        &paper::F1_TEST,
    );
    for k in 1..=5 {
        row(
            &mut o,
            &format!("reward F1 Type {k}, last update"),
            reward_last(run, &format!("f1_type{k}")),
            &paper::F1_TYPES,
        );
    }
    row(
        &mut o,
        "reward F1 held-out (epochs.csv)",
        value_at(run, "reward_f1", fmt3),
        &Ref {
            value: "not reported (the paper uses it only as the stopping criterion)",
            source: "supplementary \"Implementation details\", paragraph \"Reward function training schedule\"",
        },
    );
    row(
        &mut o,
        "zero-shot reward F1 test (epochs.csv)",
        value_at(run, "reward_f1_zs_test", fmt3),
        &paper::F1_TYPES,
    );
    row(
        &mut o,
        "adaptation: water touched target",
        value_at(run, "adapt_water", fmt3),
        &paper::ADAPTATION,
    );
    row(
        &mut o,
        "adaptation: food touched target",
        value_at(run, "adapt_food", fmt3),
        &paper::ADAPTATION,
    );
    row(&mut o, "imagination onset", onset, &paper::ONSET);
    row(
        &mut o,
        "throughput, episodes/s",
        median_of(run, "episodes_per_s", fmt2),
        &paper::EPISODES_PER_S,
    );
    row(
        &mut o,
        "epoch duration, s",
        median_of(run, "epoch_seconds", fmt1),
        &paper::EPOCH_SECONDS,
    );
    let _ = writeln!(
        o,
        "\nThe paper's reward F1 comes from an offline benchmark (trained on 50k trajectories of a trained policy); the F1 of a co-trained reward function is measured on the run's own data and is not the same quantity.\n"
    );

    let skipped: Vec<String> = skipped
        .iter()
        .map(|s| format!("`{}`: {}", s.name, s.reason))
        .collect();
    plots_section(&mut o, figs, &skipped);
    if !run.notes.is_empty() {
        let _ = writeln!(o, "## Notes\n");
        for n in &run.notes {
            let _ = writeln!(o, "- {n}");
        }
        let _ = writeln!(o);
    }
    o
}

/// The "Plots" section (each figure with its image) and, if any, the "Skipped plots" list.
pub fn plots_section(o: &mut String, figs: &[Figure], skipped: &[String]) {
    let _ = writeln!(o, "## Plots\n");
    for f in figs {
        let _ = writeln!(
            o,
            "- `plots/{n}.png` (and `.svg`): {t}\n\n  ![{n}](plots/{n}.png)\n",
            n = f.name,
            t = f.title
        );
    }
    if !skipped.is_empty() {
        let _ = writeln!(o, "## Skipped plots\n");
        for s in skipped {
            let _ = writeln!(o, "- {s}");
        }
        let _ = writeln!(o);
    }
}
