//! The sweep file (or the same on the command line), validated into a [`Sweep`].
//!
//! Every error is one line naming the file, the key and the reason, e.g.
//! `fig3.toml: resources.cores: 0 is not a core count (at least 1)` or
//! `fig3.toml: condition[1].preset: unknown preset "papr" (known: …)`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use imagine_contract::run_id;
use serde::Deserialize;

use crate::error::{Error, IoContext};

/// Cores per run when the sweep does not say (the 2-core machines of docs/results.md).
pub const DEFAULT_CORES: usize = 2;
/// Seconds between Slurm's warning SIGTERM and the end of a task's time (`--signal=B:TERM@…`):
/// the launcher waits up to its stop grace (120 s) for the learner's checkpoint, then 5 s more.
pub const DEFAULT_GRACE_SECONDS: u64 = 180;
/// Where runs go when the sweep does not say, relative to the repository root (the launcher's
/// own default).
pub const DEFAULT_RUNS_DIR: &str = "runs";

/// The sweep file as written; `deny_unknown_fields` turns a misspelt key into an error.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: Option<String>,
    runs_dir: Option<String>,
    seeds: Option<toml::Value>,
    #[serde(default)]
    resources: ResourcesFile,
    #[serde(default)]
    slurm: SlurmFile,
    #[serde(default, rename = "condition")]
    conditions: Vec<ConditionFile>,
}

#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct ResourcesFile {
    cores: Option<i64>,
    gpu: Option<toml::Value>,
    time_limit: Option<String>,
}

#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct SlurmFile {
    partition: Option<String>,
    account: Option<String>,
    #[serde(default)]
    extra: Vec<String>,
    grace_seconds: Option<i64>,
    max_parallel: Option<i64>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct ConditionFile {
    name: String,
    preset: String,
    #[serde(default)]
    overrides: toml::Table,
}

/// What the command line says about the sweep (a sweep file, or everything on the line; a
/// value given here overrides the file's).
#[derive(Debug, Clone, Default)]
pub struct SweepArgs {
    /// The sweep file.
    pub file: Option<PathBuf>,
    /// `--presets a,b`: one condition per preset, named after it (no file).
    pub presets: Option<String>,
    /// `--seeds 0-4` or `--seeds 0,3,7`.
    pub seeds: Option<String>,
    /// `--name NAME`.
    pub name: Option<String>,
    /// `--cores N` per run.
    pub cores: Option<usize>,
    /// `--runs-dir DIR` (relative to the current directory).
    pub runs_dir: Option<PathBuf>,
}

/// A validated sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// The sweep's name: the first part of every run id and the name of its directory.
    pub name: String,
    /// Where it came from, for messages: the file, or "command line".
    pub origin: String,
    /// Where the runs and the sweep directory go (absolute).
    pub runs_dir: PathBuf,
    /// The seeds, in the order given, without repeats.
    pub seeds: Vec<u64>,
    /// The conditions, in the order given.
    pub conditions: Vec<Condition>,
    /// What each run needs.
    pub resources: Resources,
    /// Slurm-only settings.
    pub slurm: SlurmOptions,
}

/// One condition: a preset and the values that replace some of its keys.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// The condition's name (part of its run ids, and its group in the report).
    pub name: String,
    /// The preset (a file `deploy/presets/<preset>.toml`).
    pub preset: String,
    /// `overrides.SECTION.KEY = VALUE` entries (see [`crate::merge`]).
    pub overrides: toml::Table,
}

/// What each run of the sweep needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Resources {
    /// Cores per run (local: the size of its core set; Slurm: `--cpus-per-task`).
    pub cores: usize,
    /// GPUs per run (Slurm `--gres=gpu:N`; 0 = none).
    pub gpus: u32,
    /// Slurm `--time` of each task, as written (`HH:MM:SS`, `D-HH:MM:SS`, minutes…).
    pub time_limit: Option<String>,
}

/// Slurm-only settings of a sweep.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SlurmOptions {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--account`.
    pub account: Option<String>,
    /// Further `sbatch` options, passed through as written.
    pub extra: Vec<String>,
    /// Seconds of warning before a time limit (`--signal=B:TERM@grace_seconds`).
    pub grace_seconds: u64,
    /// At most this many tasks at once (`--array=…%N`).
    pub max_parallel: Option<u32>,
}

/// One run of a sweep: a condition and a seed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSpec {
    /// `<sweep>-<condition>-s<seed>`.
    pub id: String,
    /// Index into [`Sweep::conditions`].
    pub condition: usize,
    /// The run's seed (`--seed`).
    pub seed: u64,
}

/// The run id of a condition's seed.
pub fn run_id(sweep: &str, condition: &str, seed: u64) -> String {
    format!("{sweep}-{condition}-s{seed}")
}

impl Sweep {
    /// Every run, seed by seed (each condition's first seeds come first, so a sweep cut short
    /// still has every condition).
    pub fn runs(&self) -> Vec<RunSpec> {
        let mut out = Vec::new();
        for &seed in &self.seeds {
            for (c, cond) in self.conditions.iter().enumerate() {
                out.push(RunSpec {
                    id: run_id(&self.name, &cond.name, seed),
                    condition: c,
                    seed,
                });
            }
        }
        out
    }

    /// Read and check the sweep that `args` describe. `presets` are the known preset names,
    /// `repo` the repository root (a relative `runs_dir` in a file is under it) and `cwd` the
    /// current directory (a relative `--runs-dir` is under it).
    pub fn resolve(
        args: &SweepArgs,
        presets: &[String],
        repo: &Path,
        cwd: &Path,
    ) -> Result<Sweep, Error> {
        let (origin, file) = match &args.file {
            Some(path) => {
                if args.presets.is_some() {
                    return Err(Error::Input(format!(
                        "{}: --presets is for a sweep given on the command line, not with a sweep file",
                        path.display()
                    )));
                }
                let text = std::fs::read_to_string(path)
                    .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
                let origin = path.display().to_string();
                let file = parse_file(&text, &origin)?;
                (origin, file)
            }
            None => {
                let origin = "command line".to_string();
                let Some(list) = &args.presets else {
                    return Err(Error::Input(
                        "give a sweep file, or --presets A,B --seeds S --name NAME (see --help)"
                            .into(),
                    ));
                };
                let conditions = list
                    .split(',')
                    .map(str::trim)
                    .filter(|p| !p.is_empty())
                    .map(|p| ConditionFile {
                        name: p.to_string(),
                        preset: p.to_string(),
                        overrides: toml::Table::new(),
                    })
                    .collect();
                let file = SweepFile {
                    name: None,
                    runs_dir: None,
                    seeds: None,
                    resources: ResourcesFile::default(),
                    slurm: SlurmFile::default(),
                    conditions,
                };
                (origin, file)
            }
        };
        let bad = |key: &str, why: String| Error::Input(format!("{origin}: {key}: {why}"));
        let cli = |key: &str, why: String| Error::Input(format!("command line: {key}: {why}"));

        let name = match (&args.name, &file.name) {
            (Some(n), _) => {
                check_name(n).map_err(|why| cli("--name", why))?;
                n.clone()
            }
            (None, Some(n)) => {
                check_name(n).map_err(|why| bad("name", why))?;
                n.clone()
            }
            (None, None) if args.file.is_some() => {
                return Err(bad(
                    "name",
                    "missing (the sweep's name, e.g. name = \"fig3\")".into(),
                ));
            }
            (None, None) => return Err(cli("--name", "missing (the sweep's name)".into())),
        };

        let seeds = match (&args.seeds, &file.seeds) {
            (Some(s), _) => parse_seed_list(s).map_err(|why| cli("--seeds", why))?,
            (None, Some(v)) => parse_seeds(v).map_err(|why| bad("seeds", why))?,
            (None, None) if args.file.is_some() => {
                return Err(bad(
                    "seeds",
                    "missing (a list such as [0, 1, 2] or a range such as \"0-9\")".into(),
                ));
            }
            (None, None) => return Err(cli("--seeds", "missing (e.g. --seeds 0-4)".into())),
        };

        if file.conditions.is_empty() {
            return Err(if args.file.is_some() {
                bad(
                    "condition",
                    "no [[condition]] entry (each needs name and preset)".into(),
                )
            } else {
                cli("--presets", "no preset named".into())
            });
        }
        let mut conditions = Vec::new();
        let mut seen = BTreeSet::new();
        for (i, c) in file.conditions.into_iter().enumerate() {
            let key = |k: &str| {
                if args.file.is_some() {
                    format!("condition[{i}].{k}")
                } else {
                    "--presets".to_string()
                }
            };
            let err = |k: &str, why: String| {
                if args.file.is_some() {
                    bad(&key(k), why)
                } else {
                    cli(&key(k), why)
                }
            };
            check_name(&c.name).map_err(|why| err("name", why))?;
            if !seen.insert(c.name.clone()) {
                return Err(err("name", format!("\"{}\" names two conditions", c.name)));
            }
            if !presets.iter().any(|p| p == &c.preset) {
                return Err(err(
                    "preset",
                    format!(
                        "unknown preset \"{}\" (known: {})",
                        c.preset,
                        presets.join(", ")
                    ),
                ));
            }
            crate::merge::check_overrides(&c.overrides)
                .map_err(|(k, why)| err(&format!("overrides.{k}"), why))?;
            conditions.push(Condition {
                name: c.name,
                preset: c.preset,
                overrides: c.overrides,
            });
        }

        let cores = match (args.cores, file.resources.cores) {
            (Some(0), _) => {
                return Err(cli("--cores", "0 is not a core count (at least 1)".into()));
            }
            (Some(n), _) => n,
            (None, Some(n)) if n < 1 => {
                return Err(bad(
                    "resources.cores",
                    format!("{n} is not a core count (at least 1)"),
                ));
            }
            (None, Some(n)) => n as usize,
            (None, None) => DEFAULT_CORES,
        };
        let gpus = match &file.resources.gpu {
            None | Some(toml::Value::Boolean(false)) => 0,
            Some(toml::Value::Boolean(true)) => 1,
            Some(toml::Value::Integer(n)) if (0..=64).contains(n) => *n as u32,
            Some(toml::Value::Integer(n)) => {
                return Err(bad(
                    "resources.gpu",
                    format!("{n} is not a GPU count (0 to 64)"),
                ));
            }
            Some(v) => {
                return Err(bad(
                    "resources.gpu",
                    format!(
                        "expected true, false or a GPU count, found {} {v}",
                        v.type_str()
                    ),
                ));
            }
        };
        let time_limit = match &file.resources.time_limit {
            Some(t) => {
                slurm_time_seconds(t).map_err(|why| bad("resources.time_limit", why))?;
                Some(t.clone())
            }
            None => None,
        };

        let grace_seconds = match file.slurm.grace_seconds {
            Some(g) if !(1..=65535).contains(&g) => {
                return Err(bad(
                    "slurm.grace_seconds",
                    format!("{g} is out of range (1 to 65535 seconds)"),
                ));
            }
            Some(g) => g as u64,
            None => DEFAULT_GRACE_SECONDS,
        };
        if let Some(t) = &time_limit {
            let limit = slurm_time_seconds(t).expect("checked above");
            if limit <= grace_seconds {
                return Err(bad(
                    "slurm.grace_seconds",
                    format!(
                        "{grace_seconds} s of warning does not fit in resources.time_limit {t} ({limit} s)"
                    ),
                ));
            }
        }
        let max_parallel = match file.slurm.max_parallel {
            Some(n) if n < 1 => {
                return Err(bad(
                    "slurm.max_parallel",
                    format!("{n} is not a task count (at least 1)"),
                ));
            }
            Some(n) => Some(
                u32::try_from(n)
                    .map_err(|_| bad("slurm.max_parallel", format!("{n} is too large")))?,
            ),
            None => None,
        };
        for (k, opt) in [
            ("slurm.partition", &file.slurm.partition),
            ("slurm.account", &file.slurm.account),
        ] {
            if let Some(v) = opt
                && (v.is_empty() || v.contains(char::is_whitespace))
            {
                return Err(bad(k, format!("\"{v}\" is not a Slurm name")));
            }
        }
        for (i, e) in file.slurm.extra.iter().enumerate() {
            check_extra(e).map_err(|why| bad(&format!("slurm.extra[{i}]"), why))?;
        }

        let runs_dir = match (&args.runs_dir, &file.runs_dir) {
            (Some(d), _) => cwd.join(d),
            (None, Some(d)) if d.is_empty() => {
                return Err(bad(
                    "runs_dir",
                    "empty (a directory, default \"runs\")".into(),
                ));
            }
            (None, Some(d)) => repo.join(d),
            (None, None) => repo.join(DEFAULT_RUNS_DIR),
        };

        let sweep = Sweep {
            name,
            origin,
            runs_dir: normalize(&runs_dir),
            seeds,
            conditions,
            resources: Resources {
                cores,
                gpus,
                time_limit,
            },
            slurm: SlurmOptions {
                partition: file.slurm.partition,
                account: file.slurm.account,
                extra: file.slurm.extra,
                grace_seconds,
                max_parallel,
            },
        };
        let mut ids = BTreeSet::new();
        for r in sweep.runs() {
            if !ids.insert(r.id.clone()) {
                return Err(Error::Input(format!(
                    "{}: two runs would share the run id {}",
                    sweep.origin, r.id
                )));
            }
        }
        Ok(sweep)
    }
}

/// Parse the file's TOML; a syntax error or a misspelt / mistyped key becomes one line with
/// the key's path and line.
fn parse_file(text: &str, origin: &str) -> Result<SweepFile, Error> {
    toml::from_str::<SweepFile>(text).map_err(|e| Error::Input(locate(text, origin, &e)))
}

/// One line for a TOML error: `origin: key.path: message (line N)`.
pub fn locate(text: &str, origin: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().replace('\n', " ");
    let Some(span) = e.span() else {
        return format!("{origin}: {msg}");
    };
    let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
    match key_path_at(text, span.start) {
        Some(path) if !path.is_empty() => format!("{origin}: {path}: {msg} (line {line})"),
        _ => format!("{origin} (line {line}): {msg}"),
    }
}

/// The dotted path (`condition[1].overrides.run.epochs`) of the innermost key or value of
/// `text` whose span holds byte `pos`.
pub fn key_path_at(text: &str, pos: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};
    fn in_span(s: std::ops::Range<usize>, pos: usize) -> bool {
        s.start <= pos && pos < s.end.max(s.start + 1)
    }
    fn table(t: &DeTable<'_>, pos: usize, path: &mut Vec<String>) -> bool {
        for (k, v) in t.iter() {
            let in_key = in_span(k.span(), pos);
            let in_val = in_span(v.span(), pos);
            let inside = !in_key && !in_val && value(v.get_ref(), pos, &mut Vec::new());
            if in_key || in_val || inside {
                path.push(k.get_ref().to_string());
                if !in_key {
                    value(v.get_ref(), pos, path);
                }
                return true;
            }
        }
        false
    }
    fn value(v: &DeValue<'_>, pos: usize, path: &mut Vec<String>) -> bool {
        match v {
            DeValue::Table(t) => table(t, pos, path),
            DeValue::Array(a) => {
                for (i, e) in a.iter().enumerate() {
                    let mut sub = Vec::new();
                    if in_span(e.span(), pos) || value(e.get_ref(), pos, &mut sub) {
                        if let Some(last) = path.last_mut() {
                            last.push_str(&format!("[{i}]"));
                        } else {
                            path.push(format!("[{i}]"));
                        }
                        if sub.is_empty() {
                            value(e.get_ref(), pos, &mut sub);
                        }
                        path.extend(sub);
                        return true;
                    }
                }
                false
            }
            _ => false,
        }
    }
    let doc = DeTable::parse(text).ok()?;
    let mut path = Vec::new();
    table(doc.get_ref(), pos, &mut path).then(|| path.join("."))
}

/// A sweep or condition name: part of run ids, so made of the contract's run-id characters
/// (`imagine_contract::run_id`: letters, digits, `-` and `_`) and no longer than a run id.
fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("empty (use letters, digits, '-' or '_')".into());
    }
    if let Some(c) = name.chars().find(|&c| !run_id::is_id_char(c)) {
        return Err(format!(
            "\"{name}\" has '{c}' (use letters, digits, '-' or '_': it is part of run ids)"
        ));
    }
    if name.len() > run_id::MAX_LEN {
        return Err(format!(
            "\"{name}\" is longer than {} characters",
            run_id::MAX_LEN
        ));
    }
    Ok(())
}

/// `seeds` in the file: a list of integers, or a string of ranges and numbers.
fn parse_seeds(v: &toml::Value) -> Result<Vec<u64>, String> {
    match v {
        toml::Value::String(s) => parse_seed_list(s),
        toml::Value::Integer(n) => parse_seed_list(&n.to_string()),
        toml::Value::Array(a) => {
            let mut out = Vec::new();
            for (i, x) in a.iter().enumerate() {
                match x {
                    toml::Value::Integer(n) if *n >= 0 => out.push(*n as u64),
                    other => {
                        return Err(format!(
                            "[{i}]: expected a seed (an integer ≥ 0), found {}",
                            describe(other)
                        ));
                    }
                }
            }
            dedup(out)
        }
        other => Err(format!(
            "expected a list such as [0, 1, 2] or a range such as \"0-9\", found {}",
            describe(other)
        )),
    }
}

/// Seeds written as `"0-9"`, `"0,3,7"` or `"0-4,10-14"`.
pub fn parse_seed_list(s: &str) -> Result<Vec<u64>, String> {
    let mut out = Vec::new();
    if s.trim().is_empty() {
        return Err("empty (e.g. \"0-9\" or \"0,3,7\")".into());
    }
    for part in s.split(',') {
        let part = part.trim();
        let num = |t: &str| {
            t.trim().parse::<u64>().map_err(|_| {
                format!(
                    "\"{part}\" in \"{s}\" is not a seed or a range (e.g. \"0-9\" or \"0,3,7\")"
                )
            })
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!(
                        "range \"{part}\" is empty (its start is after its end)"
                    ));
                }
                if b - a >= 100_000 {
                    return Err(format!("range \"{part}\" has more than 100000 seeds"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    dedup(out)
}

fn dedup(seeds: Vec<u64>) -> Result<Vec<u64>, String> {
    let mut seen = BTreeSet::new();
    for s in &seeds {
        if !seen.insert(*s) {
            return Err(format!("seed {s} is given twice"));
        }
    }
    if seeds.is_empty() {
        return Err("no seed".into());
    }
    Ok(seeds)
}

fn describe(v: &toml::Value) -> String {
    format!("{} {v}", v.type_str())
}

/// Seconds in a Slurm time (`MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`, `D-HH:MM:SS`).
pub fn slurm_time_seconds(t: &str) -> Result<u64, String> {
    let bad = || {
        format!("\"{t}\" is not a Slurm time (MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)")
    };
    let num = |s: &str| -> Result<u64, String> {
        if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(num(d)?), r),
        None => (None, t),
    };
    let parts: Vec<u64> = rest.split(':').map(num).collect::<Result<_, _>>()?;
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(d), [h]) => d * 86400 + h * 3600,
        (Some(d), [h, m]) => d * 86400 + h * 3600 + m * 60,
        (Some(d), [h, m, s]) => d * 86400 + h * 3600 + m * 60 + s,
        _ => return Err(bad()),
    };
    if secs == 0 {
        return Err(format!("\"{t}\" is no time at all"));
    }
    Ok(secs)
}

/// The options the generated script sets itself; `slurm.extra` may not set them again.
const GENERATED_OPTIONS: &[(&str, &str)] = &[
    ("--array", "one task per run, made by the sweeper"),
    ("--cpus-per-task", "set by resources.cores"),
    ("--time", "set by resources.time_limit"),
    ("--gres", "set by resources.gpu"),
    ("--signal", "set by slurm.grace_seconds"),
    ("--requeue", "always set"),
    ("--no-requeue", "the sweep's tasks must be requeueable"),
    (
        "--output",
        "the sweeper puts task logs under <runs_dir>/<sweep>/slurm/",
    ),
    (
        "--error",
        "the sweeper puts task logs under <runs_dir>/<sweep>/slurm/",
    ),
    (
        "--open-mode",
        "always append, so a requeued task keeps its earlier log",
    ),
    ("--job-name", "imagine-<sweep>"),
    ("--partition", "set by slurm.partition"),
    ("--account", "set by slurm.account"),
];

fn check_extra(e: &str) -> Result<(), String> {
    if !e.starts_with("--") || e.len() < 3 || e.contains('\n') {
        return Err(format!(
            "\"{e}\" is not an sbatch option (write --NAME or --NAME=VALUE)"
        ));
    }
    let opt = e.split('=').next().unwrap_or(e);
    if let Some((_, why)) = GENERATED_OPTIONS.iter().find(|(o, _)| *o == opt) {
        return Err(format!("\"{e}\": {opt} is {why}"));
    }
    Ok(())
}

/// `a/./b/../c` → `a/c` without touching the file system (the runs dir may not exist yet).
fn normalize(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    out
}

/// The preset names in `<repo>/deploy/presets/`, sorted.
pub fn known_presets(repo: &Path) -> Result<Vec<String>, Error> {
    let dir = repo.join("deploy/presets");
    let mut out: Vec<String> = std::fs::read_dir(&dir)
        .at(&dir)?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_suffix(".toml").map(String::from)
        })
        .collect();
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn presets() -> Vec<String> {
        ["no-imagination", "paper", "smoke"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    fn from_text(text: &str) -> Result<Sweep, Error> {
        let dir = std::env::temp_dir().join(format!(
            "imagine-sweep-spec-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.toml");
        std::fs::write(&f, text).unwrap();
        let args = SweepArgs {
            file: Some(f),
            ..Default::default()
        };
        let r = Sweep::resolve(&args, &presets(), Path::new("/repo"), Path::new("/cwd"));
        let _ = std::fs::remove_dir_all(&dir);
        r.map_err(|e| match e {
            Error::Input(m) => {
                Error::Input(m.replacen(&format!("{}", dir.join("s.toml").display()), "s.toml", 1))
            }
            other => other,
        })
    }

    static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

    fn err(text: &str) -> String {
        match from_text(text) {
            Err(Error::Input(m)) => m,
            other => panic!("expected an input error, got {other:?}"),
        }
    }

    const GOOD: &str = r#"
name = "fig3"
seeds = "0-2"
runs_dir = "/scratch/runs"

[resources]
cores = 4
gpu = true
time_limit = "1-12:00:00"

[slurm]
partition = "cpu"
account = "proj"
extra = ["--qos=long", "--mem=8G"]
grace_seconds = 200
max_parallel = 8

[[condition]]
name = "early"
preset = "paper"

[[condition]]
name = "never"
preset = "no-imagination"
overrides.run.epochs = 20
overrides.social_partner.availability = { kind = "probability", p = 0.5 }
"#;

    #[test]
    fn a_full_file_resolves() {
        let s = from_text(GOOD).unwrap();
        assert_eq!(s.name, "fig3");
        assert_eq!(s.seeds, vec![0, 1, 2]);
        assert_eq!(s.runs_dir, PathBuf::from("/scratch/runs"));
        assert_eq!(
            s.resources,
            Resources {
                cores: 4,
                gpus: 1,
                time_limit: Some("1-12:00:00".into())
            }
        );
        assert_eq!(s.slurm.partition.as_deref(), Some("cpu"));
        assert_eq!(s.slurm.account.as_deref(), Some("proj"));
        assert_eq!(s.slurm.extra, vec!["--qos=long", "--mem=8G"]);
        assert_eq!(s.slurm.grace_seconds, 200);
        assert_eq!(s.slurm.max_parallel, Some(8));
        assert_eq!(s.conditions.len(), 2);
        assert_eq!(s.conditions[1].preset, "no-imagination");
        assert_eq!(
            s.conditions[1].overrides["run"]["epochs"].as_integer(),
            Some(20)
        );
    }

    #[test]
    fn defaults_apply() {
        let s = from_text(
            "name = \"x\"\nseeds = [3, 1]\n[[condition]]\nname = \"a\"\npreset = \"smoke\"\n",
        )
        .unwrap();
        assert_eq!(s.seeds, vec![3, 1]);
        assert_eq!(s.runs_dir, PathBuf::from("/repo/runs"));
        assert_eq!(s.resources.cores, DEFAULT_CORES);
        assert_eq!(s.resources.gpus, 0);
        assert_eq!(s.resources.time_limit, None);
        assert_eq!(
            s.slurm,
            SlurmOptions {
                grace_seconds: DEFAULT_GRACE_SECONDS,
                ..Default::default()
            }
        );
    }

    #[test]
    fn run_ids_and_order() {
        let s = from_text(GOOD).unwrap();
        let ids: Vec<String> = s.runs().into_iter().map(|r| r.id).collect();
        assert_eq!(
            ids,
            [
                "fig3-early-s0",
                "fig3-never-s0",
                "fig3-early-s1",
                "fig3-never-s1",
                "fig3-early-s2",
                "fig3-never-s2"
            ]
        );
        assert_eq!(run_id("a", "b-c", 17), "a-b-c-s17");
    }

    #[test]
    fn unknown_keys_are_named_with_their_path() {
        let e = err("nmae = \"x\"\nseeds = \"0-1\"\n");
        assert!(e.starts_with("s.toml: nmae: unknown field `nmae`"), "{e}");
        assert!(e.ends_with("(line 1)"), "{e}");
        let e = err("name = \"x\"\nseeds = \"0-1\"\n[resources]\ncpus = 2\n");
        assert!(
            e.starts_with("s.toml: resources.cpus: unknown field `cpus`"),
            "{e}"
        );
        assert!(e.contains("(line 4)"), "{e}");
        let e = err(
            "name = \"x\"\nseeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n[[condition]]\nname = \"b\"\npresett = \"paper\"\n",
        );
        assert!(
            e.starts_with("s.toml: condition[1].presett: unknown field"),
            "{e}"
        );
        let e = err("name = \"x\"\nseeds = \"0-1\"\n[slurm]\npartiton = \"a\"\n");
        assert!(
            e.starts_with("s.toml: slurm.partiton: unknown field `partiton`"),
            "{e}"
        );
        assert!(!e.contains('\n'), "one line: {e}");
    }

    #[test]
    fn mistyped_values_are_named() {
        let e = err("name = \"x\"\nseeds = \"0-1\"\n[resources]\ncores = \"two\"\n");
        assert!(
            e.starts_with("s.toml: resources.cores: invalid type"),
            "{e}"
        );
        let e = err(
            "name = \"x\"\nseeds = \"0-1\"\n[resources]\ncores = 0\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert_eq!(
            e,
            "s.toml: resources.cores: 0 is not a core count (at least 1)"
        );
        let e = err(
            "name = \"x\"\nseeds = \"0-1\"\n[resources]\ngpu = \"yes\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert!(
            e.starts_with("s.toml: resources.gpu: expected true, false or a GPU count"),
            "{e}"
        );
        let e = err("name = \"x\"\nseeds = \"0-1\n");
        assert!(e.starts_with("s.toml"), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }

    #[test]
    fn presets_and_names_are_checked() {
        let e =
            err("name = \"x\"\nseeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"papr\"\n");
        assert_eq!(
            e,
            "s.toml: condition[0].preset: unknown preset \"papr\" (known: no-imagination, paper, smoke)"
        );
        let e = err(
            "name = \"x y\"\nseeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert!(e.starts_with("s.toml: name: \"x y\" has ' '"), "{e}");
        let e = err(
            "name = \"x\"\nseeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n[[condition]]\nname = \"a\"\npreset = \"smoke\"\n",
        );
        assert_eq!(e, "s.toml: condition[1].name: \"a\" names two conditions");
        let e = err("name = \"x\"\nseeds = \"0-1\"\n");
        assert!(
            e.starts_with("s.toml: condition: no [[condition]] entry"),
            "{e}"
        );
        let e = err("seeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n");
        assert!(e.starts_with("s.toml: name: missing"), "{e}");
        let e = err("name = \"x\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n");
        assert!(e.starts_with("s.toml: seeds: missing"), "{e}");
        let e = err(
            "name = \"x\"\nseeds = \"0-1\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\noverrides.epochs = 3\n",
        );
        assert!(
            e.starts_with("s.toml: condition[0].overrides.epochs: expected a config section"),
            "{e}"
        );
    }

    #[test]
    fn seed_ranges() {
        assert_eq!(parse_seed_list("0-9").unwrap(), (0..10).collect::<Vec<_>>());
        assert_eq!(parse_seed_list("0,3,7").unwrap(), vec![0, 3, 7]);
        assert_eq!(
            parse_seed_list("0-2, 10-11").unwrap(),
            vec![0, 1, 2, 10, 11]
        );
        assert_eq!(parse_seed_list("5").unwrap(), vec![5]);
        assert!(parse_seed_list("5-3").unwrap_err().contains("is empty"));
        assert!(
            parse_seed_list("0-2,2")
                .unwrap_err()
                .contains("seed 2 is given twice")
        );
        assert!(
            parse_seed_list("a-b")
                .unwrap_err()
                .contains("is not a seed or a range")
        );
        assert!(parse_seed_list("-1").unwrap_err().contains("is not a seed"));
        assert!(parse_seed_list("").unwrap_err().contains("empty"));
        let e =
            err("name = \"x\"\nseeds = [0, -1]\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n");
        assert!(e.starts_with("s.toml: seeds: [1]: expected a seed"), "{e}");
        let e = err("name = \"x\"\nseeds = 1.5\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n");
        assert!(e.starts_with("s.toml: seeds: expected a list"), "{e}");
    }

    #[test]
    fn slurm_times() {
        assert_eq!(slurm_time_seconds("24:00:00"), Ok(86400));
        assert_eq!(slurm_time_seconds("90"), Ok(5400));
        assert_eq!(slurm_time_seconds("10:30"), Ok(630));
        assert_eq!(slurm_time_seconds("2-00:00:00"), Ok(172800));
        assert_eq!(slurm_time_seconds("1-12"), Ok(129600));
        assert_eq!(slurm_time_seconds("1-01:30"), Ok(91800));
        for bad in ["", "1:2:3:4", "x", "1h", "-5", "0", "1-"] {
            assert!(slurm_time_seconds(bad).is_err(), "{bad}");
        }
        let e = err(
            "name = \"x\"\nseeds = \"0\"\n[resources]\ntime_limit = \"1h\"\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert!(
            e.starts_with("s.toml: resources.time_limit: \"1h\" is not a Slurm time"),
            "{e}"
        );
        let e = err(
            "name = \"x\"\nseeds = \"0\"\n[resources]\ntime_limit = \"2\"\n[slurm]\ngrace_seconds = 120\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert!(
            e.starts_with("s.toml: slurm.grace_seconds: 120 s of warning does not fit"),
            "{e}"
        );
    }

    #[test]
    fn extra_sbatch_options_are_checked() {
        let e = err(
            "name = \"x\"\nseeds = \"0\"\n[slurm]\nextra = [\"--qos=a\", \"--time=1:00:00\"]\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert_eq!(
            e,
            "s.toml: slurm.extra[1]: \"--time=1:00:00\": --time is set by resources.time_limit"
        );
        let e = err(
            "name = \"x\"\nseeds = \"0\"\n[slurm]\nextra = [\"qos=a\"]\n[[condition]]\nname = \"a\"\npreset = \"paper\"\n",
        );
        assert!(
            e.starts_with("s.toml: slurm.extra[0]: \"qos=a\" is not an sbatch option"),
            "{e}"
        );
    }

    #[test]
    fn the_command_line_form() {
        let args = SweepArgs {
            presets: Some("paper,no-imagination".into()),
            seeds: Some("0-4".into()),
            name: Some("quick".into()),
            cores: Some(1),
            runs_dir: Some("out".into()),
            file: None,
        };
        let s = Sweep::resolve(&args, &presets(), Path::new("/repo"), Path::new("/cwd")).unwrap();
        assert_eq!(s.origin, "command line");
        assert_eq!(s.runs_dir, PathBuf::from("/cwd/out"));
        assert_eq!(s.resources.cores, 1);
        assert_eq!(s.seeds.len(), 5);
        let names: Vec<&str> = s.conditions.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["paper", "no-imagination"]);
        assert_eq!(s.runs()[1].id, "quick-no-imagination-s0");

        let mut bad = args.clone();
        bad.presets = Some("paper,nope".into());
        let e =
            Sweep::resolve(&bad, &presets(), Path::new("/repo"), Path::new("/cwd")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "command line: --presets: unknown preset \"nope\" (known: no-imagination, paper, smoke)"
        );
        let mut bad = args.clone();
        bad.name = None;
        let e =
            Sweep::resolve(&bad, &presets(), Path::new("/repo"), Path::new("/cwd")).unwrap_err();
        assert!(
            e.to_string().starts_with("command line: --name: missing"),
            "{e}"
        );
        let mut bad = args;
        bad.seeds = Some("3-1".into());
        let e =
            Sweep::resolve(&bad, &presets(), Path::new("/repo"), Path::new("/cwd")).unwrap_err();
        assert!(
            e.to_string().starts_with("command line: --seeds: range"),
            "{e}"
        );
    }

    #[test]
    fn command_line_values_override_the_file() {
        let dir = std::env::temp_dir().join(format!("imagine-sweep-over-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.toml");
        std::fs::write(&f, GOOD).unwrap();
        let args = SweepArgs {
            file: Some(f),
            seeds: Some("7".into()),
            cores: Some(1),
            runs_dir: Some("here".into()),
            name: Some("other".into()),
            presets: None,
        };
        let s = Sweep::resolve(&args, &presets(), Path::new("/repo"), Path::new("/cwd")).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(s.seeds, vec![7]);
        assert_eq!(s.resources.cores, 1);
        assert_eq!(s.runs_dir, PathBuf::from("/cwd/here"));
        assert_eq!(s.name, "other");
    }
}
