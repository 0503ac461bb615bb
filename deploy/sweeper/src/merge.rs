//! A condition's config: its preset with the condition's overrides applied.
//!
//! `overrides` mirrors the run config's sections: `overrides.run.epochs = 20` replaces
//! `[run] epochs` of the preset. Sections merge key by key; each key's value replaces the
//! preset's **wholesale**, tables included, because a table value such as
//! `availability = { kind = "probability", p = 0.5 }` selects a variant: merging its fields into
//! the preset's `{ kind = "first_episodes", episodes = 10020 }` would mix two variants.

use toml::{Table, Value};

/// Check the shape of `overrides`: every top-level entry is a section (a table). Returns the
/// offending key and the reason. Whether a key exists in the run config is checked against
/// the real schema when the condition is written (see [`crate::prepare`]).
pub fn check_overrides(overrides: &Table) -> Result<(), (String, String)> {
    for (section, v) in overrides {
        if !v.is_table() {
            return Err((
                section.clone(),
                format!(
                    "expected a config section (e.g. overrides.run.epochs = 20), found {} {v}",
                    v.type_str()
                ),
            ));
        }
    }
    Ok(())
}

/// The preset's table with `overrides` applied (see the module docs for the rule).
pub fn merge_overrides(preset: &Table, overrides: &Table) -> Table {
    let mut out = preset.clone();
    for (section, values) in overrides {
        let Some(values) = values.as_table() else {
            // check_overrides refuses this before any merge; keep the value as given.
            out.insert(section.clone(), values.clone());
            continue;
        };
        let target = out
            .entry(section.clone())
            .or_insert_with(|| Value::Table(Table::new()));
        if !target.is_table() {
            *target = Value::Table(Table::new());
        }
        let target = target.as_table_mut().expect("made a table above");
        for (k, v) in values {
            target.insert(k.clone(), v.clone());
        }
    }
    out
}

/// Every `SECTION.KEY` of `overrides` that `schema` (a fully resolved config, every key
/// written out) does not have, with the keys the section does have.
pub fn unknown_override_keys(overrides: &Table, schema: &Table) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (section, values) in overrides {
        let Some(known) = schema.get(section).and_then(Value::as_table) else {
            let sections: Vec<&str> = schema.keys().map(String::as_str).collect();
            out.push((
                section.clone(),
                format!("unknown config section (known: {})", sections.join(", ")),
            ));
            continue;
        };
        for key in values.as_table().into_iter().flat_map(|t| t.keys()) {
            if !known.contains_key(key) {
                let keys: Vec<&str> = known.keys().map(String::as_str).collect();
                out.push((
                    format!("{section}.{key}"),
                    format!(
                        "unknown key (the {section} section has: {})",
                        keys.join(", ")
                    ),
                ));
            }
        }
    }
    out
}

/// The first key (dotted) whose value differs between two configs, with both values
/// (`None` where one side lacks the key).
pub fn first_difference(a: &Table, b: &Table) -> Option<(String, Option<Value>, Option<Value>)> {
    fn walk(prefix: &str, a: &Table, b: &Table) -> Option<(String, Option<Value>, Option<Value>)> {
        let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
        keys.sort();
        keys.dedup();
        for k in keys {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match (a.get(k), b.get(k)) {
                (Some(Value::Table(x)), Some(Value::Table(y))) => {
                    if let Some(d) = walk(&path, x, y) {
                        return Some(d);
                    }
                }
                (x, y) if x != y => return Some((path, x.cloned(), y.cloned())),
                _ => {}
            }
        }
        None
    }
    walk("", a, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(s: &str) -> Table {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn overrides_replace_keys_and_keep_the_rest() {
        let preset = t("[run]\nepochs = 3\nactors = 2\n[eval]\ntest_every = 2\n");
        let over = t("[run]\nepochs = 20\n[policy]\nbatch_per_worker = 16\n");
        let m = merge_overrides(&preset, &over);
        assert_eq!(
            m,
            t(
                "[run]\nepochs = 20\nactors = 2\n[eval]\ntest_every = 2\n[policy]\nbatch_per_worker = 16\n"
            )
        );
    }

    #[test]
    fn a_table_value_is_replaced_wholesale() {
        let preset = t(
            "[social_partner]\navailability = { kind = \"first_episodes\", episodes = 10020 }\nfeedback = \"exhaustive\"\n",
        );
        let over = t("[social_partner]\navailability = { kind = \"probability\", p = 0.5 }\n");
        let m = merge_overrides(&preset, &over);
        assert_eq!(
            m,
            t(
                "[social_partner]\navailability = { kind = \"probability\", p = 0.5 }\nfeedback = \"exhaustive\"\n"
            )
        );
        let preset = t("[imagination]\nonset = { from_epoch = 0 }\n");
        let m = merge_overrides(&preset, &t("[imagination]\nonset = \"never\"\n"));
        assert_eq!(m, t("[imagination]\nonset = \"never\"\n"));
    }

    #[test]
    fn shapes_and_keys_are_checked() {
        assert!(check_overrides(&t("[run]\nepochs = 1\n")).is_ok());
        let (k, why) = check_overrides(&t("epochs = 1\n")).unwrap_err();
        assert_eq!(k, "epochs");
        assert!(why.starts_with("expected a config section"), "{why}");
        let schema = t("[run]\nepochs = 1\nseed = 0\n[eval]\ntest_every = 10\n");
        assert!(unknown_override_keys(&t("[run]\nepochs = 5\n"), &schema).is_empty());
        assert_eq!(
            unknown_override_keys(&t("[run]\nepoch = 5\n"), &schema),
            vec![(
                "run.epoch".to_string(),
                "unknown key (the run section has: epochs, seed)".to_string()
            )]
        );
        assert_eq!(
            unknown_override_keys(&t("[rn]\nepochs = 5\n"), &schema)[0],
            (
                "rn".to_string(),
                "unknown config section (known: eval, run)".to_string()
            )
        );
    }

    #[test]
    fn the_first_difference_is_named() {
        let a = t("[run]\nepochs = 6\nseed = 0\n[eval]\nx = 1\n");
        assert_eq!(first_difference(&a, &a), None);
        let b = t("[run]\nepochs = 8\nseed = 0\n[eval]\nx = 1\n");
        assert_eq!(
            first_difference(&a, &b),
            Some((
                "run.epochs".into(),
                Some(Value::Integer(6)),
                Some(Value::Integer(8))
            ))
        );
        let c = t("[run]\nepochs = 6\nseed = 0\n");
        assert_eq!(first_difference(&a, &c).map(|d| d.0), Some("eval".into()));
    }
}
