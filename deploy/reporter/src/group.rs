//! Comparing groups of runs (conditions × seeds): mean ± sem curves and Welch's t-tests on
//! the final SR_test and I2C_test, the comparison the paper makes between conditions.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::data::{InputError, Run};
use crate::paper;
use crate::plot::{self, Figure, Line, VLine};
use crate::report::{X_EPISODES, Y_I2C, Y_SR, fmt_int, fmt3};
use crate::stats;

/// A named condition and its runs.
#[derive(Debug)]
pub struct Group {
    /// The name given on the command line.
    pub name: String,
    /// Its runs, in command-line order.
    pub runs: Vec<Run>,
}

/// The significance level of the tests.
pub const ALPHA: f64 = 0.05;

/// Parse `NAME=DIR,DIR…` into the name and the directories.
pub fn parse_spec(spec: &str) -> Result<(String, Vec<PathBuf>), InputError> {
    let bad = |why: &str| {
        InputError(format!(
            "--group \"{spec}\": {why} (expected NAME=DIR[,DIR…], e.g. imagination=runs/a,runs/b)"
        ))
    };
    let (name, dirs) = spec.split_once('=').ok_or_else(|| bad("no '='"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(bad("empty group name"));
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_.+".contains(c))
    {
        return Err(bad("a group name may only use letters, digits and - _ . +"));
    }
    let dirs: Vec<PathBuf> = dirs
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .collect();
    if dirs.is_empty() {
        return Err(bad("no run directory"));
    }
    Ok((name.to_string(), dirs))
}

/// Per-epoch mean ± sem of one column across a group's runs: (mean episodes, mean, sem, n).
pub fn aligned(runs: &[Run], col: &str) -> Vec<(f64, f64, Option<f64>, usize)> {
    let mut by_epoch: BTreeMap<i64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for r in runs {
        let Some(c) = r.epochs.col(col) else {
            continue;
        };
        for (i, v) in c.iter().enumerate() {
            let (Some(v), Some(x)) = (*v, r.epochs.get("episodes", i)) else {
                continue;
            };
            // Epochs are integers; the key tolerates a writer printing "3.0".
            let key = (r.epoch_of(i) * 1000.0).round() as i64;
            let e = by_epoch.entry(key).or_default();
            e.0.push(x);
            e.1.push(v);
        }
    }
    by_epoch
        .into_values()
        .map(|(xs, vs)| {
            (
                stats::mean(&xs).unwrap_or(0.0),
                stats::mean(&vs).unwrap_or(0.0),
                stats::sem(&vs),
                vs.len(),
            )
        })
        .collect()
}

fn group_figure(
    groups: &[Group],
    col: &str,
    name: &str,
    title: &str,
    y: &str,
    rate: bool,
) -> Figure {
    let mut lines = Vec::new();
    let mut vlines = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        let pts = aligned(&g.runs, col);
        let mut l = Line::new(
            format!("{} (n = {})", g.name, g.runs.len()),
            pts.iter().map(|p| (p.0, p.1)).collect(),
            plot::color(gi),
        );
        l.band = pts
            .iter()
            .filter_map(|p| p.2.map(|s| (p.0, p.1 - s, p.1 + s)))
            .collect();
        l.markers = pts.len() <= 30;
        lines.push(l);
        let onsets: Vec<f64> = g
            .runs
            .iter()
            .filter_map(|r| r.imagination_onset().map(|o| o.1))
            .collect();
        if let Some(x) = stats::mean(&onsets) {
            vlines.push(VLine {
                x,
                label: format!("onset: {}", g.name),
                color: plot::color(gi),
            });
        }
    }
    Figure {
        name: name.into(),
        title: title.into(),
        x_label: X_EPISODES.into(),
        y_label: y.into(),
        lines,
        vlines,
        y_range: if rate { Some((0.0, 1.0)) } else { None },
    }
}

/// The final value of a column in each run: last non-missing value, with its epoch.
fn finals(g: &Group, col: &str) -> Vec<(f64, f64)> {
    g.runs.iter().filter_map(|r| r.last_value(col)).collect()
}

fn mean_sem(xs: &[f64], fmt: fn(f64) -> String) -> String {
    match (stats::mean(xs), stats::sem(xs)) {
        (None, _) => "no value (n = 0)".into(),
        (Some(m), None) => format!("{} (n = 1, no sem)", fmt(m)),
        (Some(m), Some(s)) => format!("{} ± {} (n = {})", fmt(m), fmt(s), xs.len()),
    }
}

fn fmt_p(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

fn fmt_i2c(v: f64) -> String {
    format!("{v:.1}")
}

/// Draw the group plots into `out/plots/` and write `out/report.md`; returns the files.
pub fn write_groups(groups: &[Group], out: &Path) -> Result<Vec<PathBuf>, String> {
    let specs: [(&str, &str, &str, &str, bool); 6] = [
        (
            "sr_train",
            "sr_train",
            "SR on train goals (mean ± sem)",
            Y_SR,
            true,
        ),
        (
            "sr_test",
            "sr_test",
            "SR on test goals (mean ± sem)",
            Y_SR,
            true,
        ),
        (
            "i2c_train",
            "i2c_train",
            "I2C on the train set (mean ± sem)",
            Y_I2C,
            false,
        ),
        (
            "i2c_test",
            "i2c_test",
            "I2C on the test set (mean ± sem)",
            Y_I2C,
            false,
        ),
        (
            "i2c_extra",
            "i2c_extra",
            "I2C on the extra set (mean ± sem)",
            Y_I2C,
            false,
        ),
        (
            "imagined_goals",
            "imagined_goals",
            "Imagined goals (mean ± sem)",
            "goals (count)",
            false,
        ),
    ];
    let plots = out.join("plots");
    let mut written = Vec::new();
    let mut drawn = Vec::new();
    let mut skipped = Vec::new();
    for (col, name, title, y, rate) in specs {
        let fig = group_figure(groups, col, name, title, y, rate);
        if !fig.has_data() {
            skipped.push(format!(
                "`{name}`: no run of any group has values in column {col}"
            ));
            continue;
        }
        for p in plot::write(&fig, &plots)? {
            println!("wrote {}", p.display());
            written.push(p);
        }
        drawn.push(fig);
    }
    let md = markdown(groups, &drawn, &skipped);
    std::fs::create_dir_all(out).map_err(|e| format!("{}: cannot create: {e}", out.display()))?;
    let path = out.join("report.md");
    std::fs::write(&path, md).map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    println!("wrote {}", path.display());
    written.push(path);
    Ok(written)
}

/// The text of the group `report.md`.
pub fn markdown(groups: &[Group], figs: &[Figure], skipped: &[String]) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "# Group report\n");
    for g in groups {
        let names: Vec<String> = g
            .runs
            .iter()
            .map(|r| format!("`{}`", r.dir.display()))
            .collect();
        let _ = writeln!(
            o,
            "- **{}**: {} run(s): {}",
            g.name,
            g.runs.len(),
            names.join(", ")
        );
    }
    let _ = writeln!(
        o,
        "\nFinal value of a run = its last non-empty value (SR_test is measured only every few epochs). Curves are aligned by epoch; the band is ± sem across the runs that have a value at that epoch.\n"
    );

    let _ = writeln!(o, "## Final values per group (mean ± sem)\n");
    let _ = writeln!(
        o,
        "| group | runs | SR_train | SR_test | I2C_test | last epoch (min–max) |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|");
    for g in groups {
        let v = |c: &str| finals(g, c).iter().map(|x| x.0).collect::<Vec<f64>>();
        let last: Vec<f64> = g.runs.iter().map(|r| r.epoch_of(r.last_row())).collect();
        let lo = last.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = last.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {}–{} |",
            g.name,
            g.runs.len(),
            mean_sem(&v("sr_train"), fmt3),
            mean_sem(&v("sr_test"), fmt3),
            mean_sem(&v("i2c_test"), fmt_i2c),
            fmt_int(lo),
            fmt_int(hi)
        );
    }

    let _ = writeln!(o, "\n### Per run\n");
    let _ = writeln!(
        o,
        "| group | run | last epoch | SR_train | SR_test (epoch) | I2C_test |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|");
    for g in groups {
        for r in &g.runs {
            let show = |c: &str, f: fn(f64) -> String, with_epoch: bool| match r.last_value(c) {
                Some((v, e)) if with_epoch => format!("{} ({})", f(v), fmt_int(e)),
                Some((v, _)) => f(v),
                None => "—".into(),
            };
            let _ = writeln!(
                o,
                "| {} | `{}` | {} | {} | {} | {} |",
                g.name,
                r.dir.display(),
                fmt_int(r.epoch_of(r.last_row())),
                show("sr_train", fmt3, false),
                show("sr_test", fmt3, true),
                show("i2c_test", fmt_int, false)
            );
        }
    }

    let _ = writeln!(o, "\n## Welch's t-tests (two-sided, α = {ALPHA})\n");
    if groups.len() < 2 {
        let _ = writeln!(o, "Only one group: no comparison.\n");
    } else {
        let _ = writeln!(
            o,
            "| metric | A | B | A: mean ± sem (n) | B: mean ± sem (n) | t | df | p | significant |"
        );
        let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|");
        for (col, label, fmt) in [
            ("sr_test", "final SR_test", fmt3 as fn(f64) -> String),
            ("i2c_test", "final I2C_test", fmt_i2c),
        ] {
            for i in 0..groups.len() {
                for j in i + 1..groups.len() {
                    let a: Vec<f64> = finals(&groups[i], col).iter().map(|x| x.0).collect();
                    let b: Vec<f64> = finals(&groups[j], col).iter().map(|x| x.0).collect();
                    let cells = match stats::welch(&a, &b) {
                        Ok(w) => format!(
                            "{:.3} | {:.2} | {} | {}",
                            w.t,
                            w.df,
                            fmt_p(w.p),
                            if w.p < ALPHA { "yes" } else { "no" }
                        ),
                        Err(why) => format!("— | — | — | test not possible: {why}"),
                    };
                    let _ = writeln!(
                        o,
                        "| {label} | {} | {} | {} | {} | {cells} |",
                        groups[i].name,
                        groups[j].name,
                        mean_sem(&a, fmt),
                        mean_sem(&b, fmt),
                    );
                }
            }
        }
        let _ = writeln!(o);
    }

    let _ = writeln!(o, "## The paper's comparison\n");
    let _ = writeln!(
        o,
        "- SR_test: {} — {}.",
        paper::SR_TEST.value,
        paper::SR_TEST.source
    );
    let _ = writeln!(
        o,
        "- I2C_test: {} — {}.",
        paper::I2C.value,
        paper::I2C.source
    );
    let _ = writeln!(o, "- Method: {}.\n", paper::TESTS);
    let _ = writeln!(
        o,
        "This report gives ± sem; the paper's Table 1 gives ± std (std = sem · √n).\n"
    );

    crate::report::plots_section(&mut o, figs, skipped);
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_specs() {
        let (n, d) = parse_spec("imagination=runs/a, runs/b").unwrap();
        assert_eq!(n, "imagination");
        assert_eq!(d, vec![PathBuf::from("runs/a"), PathBuf::from("runs/b")]);
        assert!(parse_spec("runs/a").is_err());
        assert!(parse_spec("=runs/a").is_err());
        assert!(parse_spec("x=").is_err());
        assert!(parse_spec("a b=runs/a").is_err());
    }
}
