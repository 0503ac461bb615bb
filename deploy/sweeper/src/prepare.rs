//! Before anything runs: build the binaries, and write each condition's config once.
//!
//! A condition's file is the preset with the overrides applied, resolved by the project's own
//! `imagine-config` (the one schema every role reads: every default written out, every value
//! checked), so a sweep's runs share one exact config even if a default changes in a later
//! build. Once written, a condition file is never silently replaced: a sweep whose condition
//! now resolves differently is refused, naming the key.

use std::path::{Path, PathBuf};
use std::process::Command;

use imagine_contract::layout::RunPaths;

use crate::error::{Error, IoContext, write_atomic};
use crate::layout::Layout;
use crate::merge::{first_difference, merge_overrides, unknown_override_keys};
use crate::spec::Sweep;

/// `cargo build --release --workspace --bins -q` in `repo` (what `run_local.sh --no-build`
/// expects to find).
pub fn build(repo: &Path) -> Result<(), Error> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    eprintln!("building the workspace binaries (release)…");
    let st = Command::new(&cargo)
        .current_dir(repo)
        .args(["build", "--release", "--workspace", "--bins", "-q"])
        .status()
        .map_err(|e| Error::Failed(format!("{cargo}: {e}")))?;
    if !st.success() {
        return Err(Error::Failed(format!(
            "cargo build --release --workspace --bins failed in {}",
            repo.display()
        )));
    }
    Ok(())
}

/// The project's config resolver.
pub fn imagine_config(repo: &Path) -> Result<PathBuf, Error> {
    let bin = repo.join("target/release/imagine-config");
    if bin.is_file() {
        Ok(bin)
    } else {
        Err(Error::Input(format!(
            "{} is missing: build with `cargo build --release --workspace --bins` (or leave out --no-build)",
            bin.display()
        )))
    }
}

fn read_table(path: &Path) -> Result<toml::Table, Error> {
    let text = std::fs::read_to_string(path).at(path)?;
    toml::from_str(&text)
        .map_err(|e| Error::Input(crate::spec::locate(&text, &path.display().to_string(), &e)))
}

/// Run `imagine-config` on `file`; on failure its complaint, with the dotted key it is about
/// when it names one (by key, or by a line of `file`).
fn resolve(bin: &Path, file: Option<&Path>, out: &Path) -> Result<(), (Option<String>, String)> {
    let mut cmd = Command::new(bin);
    if let Some(f) = file {
        cmd.arg("--file").arg(f);
    }
    let o = cmd
        .arg("--out")
        .arg(out)
        .output()
        .map_err(|e| (None, format!("{}: {e}", bin.display())))?;
    if o.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&o.stderr);
    let line = err
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("failed");
    let line = line.strip_prefix("imagine-config: ").unwrap_or(line);
    let Some(f) = file else {
        return Err((None, line.to_string()));
    };
    // The merged file is ours, not the user's: turn "FILE (line N): msg" into the key on
    // line N, and "FILE: key: msg" / "key: msg" into the key.
    let fname = f.display().to_string();
    let rest = line.strip_prefix(&fname).unwrap_or(line);
    if let Some(after) = rest.strip_prefix(" (line ")
        && let Some((n, msg)) = after.split_once("): ")
        && let Ok(n) = n.parse::<usize>()
    {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        let offset: usize = text.split_inclusive('\n').take(n - 1).map(str::len).sum();
        let indent = text[offset..].len() - text[offset..].trim_start().len();
        let key = crate::spec::key_path_at(&text, offset + indent);
        return Err((key, msg.to_string()));
    }
    let rest = rest.strip_prefix(": ").unwrap_or(rest);
    match rest.split_once(": ") {
        Some((key, msg)) if !key.contains(' ') && key.contains('.') => {
            Err((Some(key.to_string()), msg.to_string()))
        }
        _ => Err((None, rest.to_string())),
    }
}

/// The `SECTION.KEY` of `overrides` that `key` (a dotted path, maybe deeper) falls under.
fn override_key(overrides: &toml::Table, key: &str) -> Option<String> {
    let mut parts = key.splitn(3, '.');
    let (section, name) = (parts.next()?, parts.next()?);
    overrides
        .get(section)?
        .as_table()?
        .contains_key(name)
        .then(|| format!("{section}.{name}"))
}

/// Check the sweep directory is ours, write `sweep.toml`, and write (or check) every
/// condition's resolved config. Returns the condition files, in condition order.
pub fn write_conditions(
    sweep: &Sweep,
    layout: &Layout,
    repo: &Path,
) -> Result<Vec<PathBuf>, Error> {
    if RunPaths::new(&layout.dir).config().exists() {
        return Err(Error::Input(format!(
            "{}: sweep name \"{}\": {} is a run directory, not a sweep's; pick another name",
            sweep.origin,
            sweep.name,
            layout.dir.display()
        )));
    }
    let bin = imagine_config(repo)?;
    let cdir = layout.conditions_dir();
    std::fs::create_dir_all(&cdir).at(&cdir)?;
    let schema_path = cdir.join(format!(".defaults.{}.toml", std::process::id()));
    resolve(&bin, None, &schema_path).map_err(|(_, why)| Error::Failed(why))?;
    let schema = read_table(&schema_path);
    let _ = std::fs::remove_file(&schema_path);
    let schema = schema?;
    let mut files = Vec::new();
    for (i, c) in sweep.conditions.iter().enumerate() {
        let at = |why: String| {
            Error::Input(format!(
                "{}: condition[{i}] \"{}\" (preset {} with its overrides): {why}",
                sweep.origin, c.name, c.preset
            ))
        };
        if let Some((key, why)) = unknown_override_keys(&c.overrides, &schema)
            .into_iter()
            .next()
        {
            return Err(Error::Input(format!(
                "{}: condition[{i}].overrides.{key}: {why}",
                sweep.origin
            )));
        }
        let preset_path = repo
            .join("deploy/presets")
            .join(format!("{}.toml", c.preset));
        let preset = read_table(&preset_path)?;
        let merged = merge_overrides(&preset, &c.overrides);
        let merged_path = cdir.join(format!(".{}.merged.{}.toml", c.name, std::process::id()));
        let resolved_path = cdir.join(format!(".{}.resolved.{}.toml", c.name, std::process::id()));
        let text = toml::to_string(&merged).map_err(|e| Error::Failed(e.to_string()))?;
        std::fs::write(&merged_path, text).at(&merged_path)?;
        let r = resolve(&bin, Some(&merged_path), &resolved_path);
        let _ = std::fs::remove_file(&merged_path);
        if let Err((key, why)) = r {
            let _ = std::fs::remove_file(&resolved_path);
            return Err(match key {
                Some(k) => match override_key(&c.overrides, &k) {
                    Some(_) => Error::Input(format!(
                        "{}: condition[{i}].overrides.{k}: {why}",
                        sweep.origin
                    )),
                    None => at(format!("{k}: {why}")),
                },
                None => at(why),
            });
        }
        let resolved_text = std::fs::read_to_string(&resolved_path).at(&resolved_path)?;
        let _ = std::fs::remove_file(&resolved_path);
        let resolved: toml::Table = toml::from_str(&resolved_text)
            .map_err(|e| Error::Failed(format!("imagine-config wrote bad TOML: {e}")))?;
        let file = layout.condition_file(&c.name);
        if file.exists() {
            let existing = read_table(&file)?;
            if let Some((key, old, new)) = first_difference(&existing, &resolved) {
                let show = |v: Option<toml::Value>| v.map_or("absent".into(), |v| v.to_string());
                return Err(Error::Input(format!(
                    "{}: condition \"{}\" now resolves differently from {} ({key}: {} there, {} now); \
                     the runs of one sweep share one config: use another sweep name, or remove {} to start over",
                    sweep.origin,
                    c.name,
                    file.display(),
                    show(old),
                    show(new),
                    layout.dir.display()
                )));
            }
        } else {
            let overrides = if c.overrides.is_empty() {
                "none".to_string()
            } else {
                toml::to_string(&c.overrides)
                    .unwrap_or_default()
                    .lines()
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let header = format!(
                "# Sweep {}, condition {}: preset {}, overrides: {overrides}\n\
                 # Resolved once by imagine-config (every default written out); every run of the\n\
                 # condition is launched with --config this file and its own --seed. Do not edit.\n\n",
                sweep.name, c.name, c.preset
            );
            write_atomic(&file, format!("{header}{resolved_text}").as_bytes())?;
        }
        files.push(file);
    }
    write_atomic(&layout.sweep_file(), describe(sweep).as_bytes())?;
    Ok(files)
}

/// `sweep.toml`: what the sweep is, for people and for the record.
pub fn describe(sweep: &Sweep) -> String {
    let mut t = toml::Table::new();
    t.insert("name".into(), sweep.name.clone().into());
    t.insert("origin".into(), sweep.origin.clone().into());
    t.insert(
        "runs_dir".into(),
        sweep.runs_dir.display().to_string().into(),
    );
    t.insert(
        "seeds".into(),
        toml::Value::Array(sweep.seeds.iter().map(|&s| (s as i64).into()).collect()),
    );
    let mut res = toml::Table::new();
    res.insert("cores".into(), (sweep.resources.cores as i64).into());
    res.insert("gpu".into(), i64::from(sweep.resources.gpus).into());
    if let Some(tl) = &sweep.resources.time_limit {
        res.insert("time_limit".into(), tl.clone().into());
    }
    t.insert("resources".into(), res.into());
    let conds: Vec<toml::Value> = sweep
        .conditions
        .iter()
        .map(|c| {
            let mut ct = toml::Table::new();
            ct.insert("name".into(), c.name.clone().into());
            ct.insert("preset".into(), c.preset.clone().into());
            if !c.overrides.is_empty() {
                ct.insert("overrides".into(), c.overrides.clone().into());
            }
            ct.into()
        })
        .collect();
    t.insert("condition".into(), conds.into());
    format!(
        "# Written by deploy/sweep (the sweep as last launched).\n{}",
        toml::to_string(&t).unwrap_or_default()
    )
}
