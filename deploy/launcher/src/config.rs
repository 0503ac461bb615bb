//! The run's configuration: resolved by the `imagine-config` binary (the one place that knows
//! the schema), compared key by key on `--resume`, and read back for the two values the
//! launcher itself needs (how many actors, how many epochs).

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use imagine_contract::overrides::Overrides;
use toml::Value;

/// Resolve `file` plus `overrides` with `imagine-config`, validate it, check the memory its
/// run needs against this machine's, and write it (atomically) to `out` when given; the error
/// is the tool's own one-line message (file, line or key, reason).
pub fn resolve(tool: &Path, file: &Path, o: &Overrides, out: Option<&Path>) -> Result<(), String> {
    let mut cmd = Command::new(tool);
    cmd.arg("--file").arg(file).arg("--check-memory");
    if let Some(out) = out {
        cmd.arg("--out").arg(out);
    }
    cmd.args(o.to_args());
    let output = cmd
        .output()
        .map_err(|e| format!("cannot run {}: {e}", tool.display()))?;
    if output.status.success() {
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    Err(stderr
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map(str::to_string)
        .unwrap_or_else(|| format!("{} failed ({})", tool.display(), output.status)))
}

/// The values of a resolved config the launcher acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSettings {
    /// run.epochs: the run ends after this many.
    pub epochs: u64,
    /// run.actors: how many actor processes to start.
    pub actors: u32,
}

impl RunSettings {
    /// Read them from a resolved `config.toml`; `shown` names the file in errors.
    pub fn parse(text: &str, shown: &str) -> Result<RunSettings, String> {
        let doc = parse_table(text, shown)?;
        let int = |key: &str| -> Result<u64, String> {
            let v = doc
                .get("run")
                .and_then(|r| r.get(key))
                .ok_or_else(|| format!("{shown}: run.{key} missing"))?;
            v.as_integer()
                .and_then(|i| u64::try_from(i).ok())
                .ok_or_else(|| format!("{shown}: run.{key}: expected an integer ≥ 0, found {v}"))
        };
        let actors = int("actors")?;
        Ok(RunSettings {
            epochs: int("epochs")?,
            actors: u32::try_from(actors)
                .ok()
                .filter(|&a| a > 0)
                .ok_or_else(|| {
                    format!("{shown}: run.actors: expected 1 or more, found {actors}")
                })?,
        })
    }
}

/// One key whose value differs between two configs (`None`: absent on that side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    /// Dotted path, e.g. `run.epochs` or `goals[1].weight`.
    pub key: String,
    /// The stored value, as TOML.
    pub old: Option<String>,
    /// The newly resolved value, as TOML.
    pub new: Option<String>,
}

impl Change {
    /// The refusal of `--resume` for this change; `stored` names the stored config.
    pub fn refusal(&self, stored: &str) -> String {
        let key = &self.key;
        match (&self.old, &self.new) {
            (Some(o), Some(n)) => format!("--resume: {key} is {o} in {stored}, {n} now"),
            (None, Some(n)) => format!("--resume: {key} is not set in {stored}, {n} now"),
            (Some(o), None) => format!("--resume: {key} is {o} in {stored}, not set now"),
            (None, None) => format!("--resume: {key} differs from {stored}"),
        }
    }
}

/// A TOML document, or one line naming `origin`, the line and the reason (toml's own message
/// spans several lines).
fn parse_table(text: &str, origin: &str) -> Result<toml::Table, String> {
    text.parse::<toml::Table>().map_err(|e| {
        let at = e
            .span()
            .map(|s| format!(" (line {})", text[..s.start].matches('\n').count() + 1))
            .unwrap_or_default();
        format!("{origin}{at}: {}", e.message())
    })
}

/// The first key, in the stored document's order, whose value differs between the stored
/// config `old` and the newly resolved `new` (named `old_origin` and `new_origin` in errors);
/// `None` when they are equal as TOML documents.
pub fn first_change(
    old: &str,
    old_origin: &str,
    new: &str,
    new_origin: &str,
) -> Result<Option<Change>, String> {
    let a = parse_table(old, old_origin)?;
    let b = parse_table(new, new_origin)?;
    let mut changes = Vec::new();
    diff_tables("", &a, &b, &mut changes);
    // toml::Table is sorted by key; "first" should mean what a reader of config.toml sees
    // first, so order by position in the stored text (keys only in the new one come last, in
    // their own document's order).
    let pos_old = key_positions(old);
    let pos_new = key_positions(new);
    let rank = |c: &Change| match pos_old.get(&c.key) {
        Some(&p) => (0, p),
        None => (1, pos_new.get(&c.key).copied().unwrap_or(usize::MAX)),
    };
    Ok(changes.into_iter().min_by_key(rank))
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

fn diff_tables(prefix: &str, a: &toml::Table, b: &toml::Table, out: &mut Vec<Change>) {
    let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        let key = join(prefix, k);
        match (a.get(k), b.get(k)) {
            (Some(Value::Table(x)), Some(Value::Table(y))) => diff_tables(&key, x, y, out),
            (Some(Value::Array(x)), Some(Value::Array(y)))
                if x.len() == y.len() && x.iter().all(Value::is_table) =>
            {
                for (i, (xv, yv)) in x.iter().zip(y).enumerate() {
                    let key = format!("{key}[{i}]");
                    match (xv, yv) {
                        (Value::Table(xt), Value::Table(yt)) => diff_tables(&key, xt, yt, out),
                        _ if same(xv, yv) => {}
                        _ => out.push(change(key, Some(xv), Some(yv))),
                    }
                }
            }
            (Some(x), Some(y)) if same(x, y) => {}
            (x, y) => out.push(change(key, x, y)),
        }
    }
}

fn change(key: String, old: Option<&Value>, new: Option<&Value>) -> Change {
    Change {
        key,
        old: old.map(render),
        new: new.map(render),
    }
}

fn render(v: &Value) -> String {
    v.to_string()
}

/// Value equality where NaN equals NaN (a config may well say `nan`, and it has not changed).
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Float(x), Value::Float(y)) => x == y || (x.is_nan() && y.is_nan()),
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q))
        }
        (Value::Table(x), Value::Table(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

/// Byte offset of every dotted key in a TOML text (tables, keys, array-of-table elements).
fn key_positions(text: &str) -> HashMap<String, usize> {
    use toml::de::{DeTable, DeValue};
    fn walk(t: &DeTable<'_>, prefix: &str, out: &mut HashMap<String, usize>) {
        for (k, v) in t.iter() {
            let key = join(prefix, k.get_ref());
            out.entry(key.clone()).or_insert(k.span().start);
            match v.get_ref() {
                DeValue::Table(t) => walk(t, &key, out),
                DeValue::Array(a) => {
                    for (i, e) in a.iter().enumerate() {
                        if let DeValue::Table(t) = e.get_ref() {
                            let key = format!("{key}[{i}]");
                            out.entry(key.clone()).or_insert(e.span().start);
                            walk(t, &key, out);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    let mut out = HashMap::new();
    if let Ok(doc) = DeTable::parse(text) {
        walk(doc.get_ref(), "", &mut out);
    }
    out
}

/// A temporary file beside the stored config for the freshly resolved one; removed on drop.
pub struct TempConfig(PathBuf);

impl TempConfig {
    /// `<run>/.config-resume-<pid>.toml`: in the run directory, so it never outlives the run
    /// somewhere else and never collides with another launcher's.
    pub fn new(run_dir: &Path) -> TempConfig {
        TempConfig(run_dir.join(format!(".config-resume-{}.toml", std::process::id())))
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempConfig {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STORED: &str = r#"[run]
seed = 1
epochs = 6
actors = 2
schedule = "lock_step"

[policy]
lr_actor = 0.001
noise = nan

[[imagination.variants]]
name = "cgh"
weight = 1.0
"#;

    #[test]
    fn equal_documents_have_no_change_whatever_the_layout() {
        let reordered = r#"
[policy]
noise = nan
lr_actor = 1e-3
[run]
actors = 2
epochs = 6
schedule = "lock_step"
seed = 1
[[imagination.variants]]
weight = 1.0
name = "cgh"
"#;
        assert_eq!(first_change(STORED, "a", reordered, "b").unwrap(), None);
    }

    #[test]
    fn the_changed_key_is_named_with_both_values() {
        let new = STORED.replace("epochs = 6", "epochs = 8");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!(c.key, "run.epochs");
        assert_eq!(
            c.refusal("runs/X/config.toml"),
            "--resume: run.epochs is 6 in runs/X/config.toml, 8 now"
        );
    }

    #[test]
    fn the_first_change_in_the_stored_order_wins() {
        // seed comes before epochs in the stored text though it sorts after it.
        let new = STORED
            .replace("seed = 1", "seed = 2")
            .replace("epochs = 6", "epochs = 7")
            .replace("lr_actor = 0.001", "lr_actor = 0.01");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!((c.key.as_str(), c.old.as_deref()), ("run.seed", Some("1")));
        let new = STORED.replace("\"lock_step\"", "\"free_running\"");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!(c.key, "run.schedule");
        assert_eq!(c.new.as_deref(), Some("\"free_running\""));
    }

    #[test]
    fn keys_in_arrays_of_tables_and_missing_keys_are_named() {
        let new = STORED.replace("weight = 1.0", "weight = 0.5");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!(c.key, "imagination.variants[0].weight");
        let new = format!("{STORED}\n[eval]\ntest_every = 10\n");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!(c.key, "eval");
        assert!(
            c.refusal("c.toml").contains("eval is not set in c.toml"),
            "{c:?}"
        );
        let new = STORED.replace("actors = 2\n", "");
        let c = first_change(STORED, "a", &new, "b").unwrap().unwrap();
        assert_eq!(
            c.refusal("c.toml"),
            "--resume: run.actors is 2 in c.toml, not set now"
        );
        // A broken stored file is one line naming it (a truncated config.toml).
        assert_eq!(
            first_change(
                "[run]\nseed = 1\nepochs =",
                "runs/X/config.toml",
                STORED,
                "b"
            )
            .unwrap_err(),
            "runs/X/config.toml (line 3): string values must be quoted, expected literal string"
        );
    }

    #[test]
    fn settings_come_from_the_run_table() {
        let s = RunSettings::parse(STORED, "c.toml").unwrap();
        assert_eq!(
            s,
            RunSettings {
                epochs: 6,
                actors: 2
            }
        );
        let e = RunSettings::parse("[run]\nepochs = 3\n", "c.toml").unwrap_err();
        assert_eq!(e, "c.toml: run.actors missing");
        let e = RunSettings::parse("[run]\nepochs = 3\nactors = 0\n", "c.toml").unwrap_err();
        assert!(e.contains("run.actors: expected 1 or more"), "{e}");
        let e = RunSettings::parse("[run]\nepochs = \"x\"\nactors = 1\n", "c.toml").unwrap_err();
        assert!(e.contains("run.epochs: expected an integer"), "{e}");
        let e = RunSettings::parse("[run]\nepochs = 3\nact", "c.toml").unwrap_err();
        assert!(
            e.starts_with("c.toml (line 3): ") && !e.contains('\n'),
            "{e}"
        );
    }
}
