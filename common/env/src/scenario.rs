//! Scenario files: an explicit scene plus an action sequence, replayed through the Playground.
//! This is the format of `../shared/data/playground_scenarios_sample.jsonl` and of
//! `playground replay FILE.json`:
//!
//! ```json
//! {"objects": [{"type": "dog", "color": "red", "rgb": [r, g, b], "size": 0.25,
//!               "position": [x, y]}, ... 3 objects],
//!  "actions": [[a0, a1, a2], ... 50 actions]}
//! ```
//!
//! Parsing checks every field and says which one is wrong (`objects[1].type: …`).

use serde_json::Value;

use crate::grammar::Split;
use crate::playground::{EPISODE_STEPS, N_OBJECTS, Object, Obs, Playground};
use crate::social_partner::{Descriptions, describe, object_from_names};

/// A scene and the actions to play in it.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// The three objects, in index order.
    pub objects: [Object; N_OBJECTS],
    /// One action per step (any length; scenario files have 50).
    pub actions: Vec<[f64; 3]>,
}

/// A bad scenario: the field path and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}{}", if field.is_empty() { String::new() } else { format!("{field}: ") }, message)]
pub struct ScenarioError {
    /// Where, e.g. `objects[2].rgb`.
    pub field: String,
    /// What was expected.
    pub message: String,
}

fn err(field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        message: message.into(),
    }
}

fn get<'a>(v: &'a Value, key: &str, path: &str) -> Result<&'a Value, ScenarioError> {
    v.get(key)
        .ok_or_else(|| err(format!("{path}{key}"), "missing field"))
}

fn number(v: &Value, field: &str) -> Result<f64, ScenarioError> {
    let x = v
        .as_f64()
        .ok_or_else(|| err(field, format!("expected a number, found {v}")))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(err(field, "expected a finite number"))
    }
}

fn numbers<const N: usize>(v: &Value, field: &str) -> Result<[f64; N], ScenarioError> {
    let a = v
        .as_array()
        .ok_or_else(|| err(field, format!("expected an array of {N} numbers")))?;
    if a.len() != N {
        return Err(err(
            field,
            format!("expected {N} numbers, found {}", a.len()),
        ));
    }
    let mut out = [0.0; N];
    for (i, x) in a.iter().enumerate() {
        out[i] = number(x, &format!("{field}[{i}]"))?;
    }
    Ok(out)
}

impl Scenario {
    /// Parse a scenario from JSON text. With `expect_steps`, the action list must have exactly
    /// that many entries.
    pub fn parse(text: &str, expect_steps: Option<usize>) -> Result<Scenario, ScenarioError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| err("", format!("malformed JSON: {e}")))?;
        Scenario::from_value(&v, expect_steps)
    }

    /// Parse a scenario from a JSON value (see [`Scenario::parse`]).
    pub fn from_value(v: &Value, expect_steps: Option<usize>) -> Result<Scenario, ScenarioError> {
        if !v.is_object() {
            return Err(err(
                "",
                "expected a JSON object with \"objects\" and \"actions\"",
            ));
        }
        let objs = get(v, "objects", "")?
            .as_array()
            .ok_or_else(|| err("objects", "expected an array of 3 objects"))?;
        if objs.len() != N_OBJECTS {
            return Err(err(
                "objects",
                format!("expected {N_OBJECTS} objects, found {}", objs.len()),
            ));
        }
        let mut objects = Vec::with_capacity(N_OBJECTS);
        for (i, o) in objs.iter().enumerate() {
            let p = format!("objects[{i}].");
            if !o.is_object() {
                return Err(err(format!("objects[{i}]"), "expected an object"));
            }
            let ty = get(o, "type", &p)?
                .as_str()
                .ok_or_else(|| err(format!("{p}type"), "expected a string"))?;
            let colour = get(o, "color", &p)?
                .as_str()
                .ok_or_else(|| err(format!("{p}color"), "expected a string"))?;
            let rgb = numbers::<3>(get(o, "rgb", &p)?, &format!("{p}rgb"))?;
            let size = number(get(o, "size", &p)?, &format!("{p}size"))?;
            if size <= 0.0 {
                return Err(err(format!("{p}size"), "expected a positive size"));
            }
            let pos = numbers::<2>(get(o, "position", &p)?, &format!("{p}position"))?;
            let obj = object_from_names(ty, colour, rgb, size, pos).map_err(|m| {
                let (field, msg) = m.split_once(": ").unwrap_or(("", &m));
                err(format!("{p}{field}"), msg)
            })?;
            objects.push(obj);
        }
        let acts = get(v, "actions", "")?
            .as_array()
            .ok_or_else(|| err("actions", "expected an array of [a0, a1, a2] actions"))?;
        if let Some(n) = expect_steps
            && acts.len() != n
        {
            return Err(err(
                "actions",
                format!("expected {n} actions, found {}", acts.len()),
            ));
        }
        let actions = acts
            .iter()
            .enumerate()
            .map(|(i, a)| numbers::<3>(a, &format!("actions[{i}]")))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Scenario {
            objects: objects.try_into().expect("three objects"),
            actions,
        })
    }

    /// Play the actions from the scene; returns o_0, every o_t and the final descriptions.
    pub fn replay(&self) -> Result<Replay, ScenarioError> {
        let mut pg = Playground::new(self.objects);
        let mut observations = Vec::with_capacity(self.actions.len() + 1);
        observations.push(pg.observation());
        for a in &self.actions {
            pg.step(*a);
            observations.push(pg.observation());
        }
        let last = *observations.last().expect("at least o_0");
        let descriptions =
            describe(pg.initial_observation(), &last).map_err(|e| err("objects", e.to_string()))?;
        Ok(Replay {
            observations,
            descriptions,
        })
    }
}

/// The result of replaying a scenario.
#[derive(Clone, Debug)]
pub struct Replay {
    /// o_0 … o_T.
    pub observations: Vec<Obs>,
    /// The social partner's descriptions of the final state.
    pub descriptions: Descriptions,
}

impl Replay {
    /// The JSON the `playground replay` command prints.
    pub fn to_json(&self) -> Value {
        let d = &self.descriptions;
        serde_json::json!({
            "initial_observation": self.observations[0].to_vec(),
            "final_observation": self.observations.last().expect("o_T").to_vec(),
            "descriptions": {
                "train": d.sorted_strings(Split::Train),
                "test": d.sorted_strings(Split::Test),
                "extra": d.sorted_strings(Split::Extra),
            }
        })
    }
}

/// Steps in a scenario file (the Playground's T).
pub const SCENARIO_STEPS: usize = EPISODE_STEPS;

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"objects": [
        {"type": "dog", "color": "red", "rgb": [0.6, 0.05, 0.05], "size": 0.25, "position": [0.5, 0.5]},
        {"type": "lamp", "color": "blue", "rgb": [0.1, 0.1, 0.85], "size": 0.25, "position": [-0.5, 0.5]},
        {"type": "water", "color": "green", "rgb": [0.05, 0.5, 0.05], "size": 0.25, "position": [0.5, -0.5]}],
        "actions": [[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1]]}"#;

    #[test]
    fn parses_and_replays() {
        let s = Scenario::parse(GOOD, None).unwrap();
        let r = s.replay().unwrap();
        assert_eq!(r.observations.len(), 5);
        let j = r.to_json();
        assert_eq!(j["initial_observation"].as_array().unwrap().len(), 120);
        let train: Vec<&str> = j["descriptions"]["train"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect();
        assert!(train.contains(&"Grasp red dog"));
    }

    #[test]
    fn bad_input_names_the_field() {
        let e = Scenario::parse(&GOOD.replace("\"dog\"", "\"dogg\""), None).unwrap_err();
        assert_eq!(e.field, "objects[0].type");
        assert!(e.message.contains("unknown object type \"dogg\""), "{e}");
        let e = Scenario::parse(&GOOD.replace("[0.5, -0.5]", "[0.5]"), None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "objects[2].position: expected 2 numbers, found 1"
        );
        let e = Scenario::parse(GOOD, Some(50)).unwrap_err();
        assert_eq!(e.to_string(), "actions: expected 50 actions, found 4");
        let e = Scenario::parse(&GOOD.replace("\"blue\"", "\"pink\""), None).unwrap_err();
        assert_eq!(e.field, "objects[1].color");
        let e = Scenario::parse("{\"objects\": [", None).unwrap_err();
        assert!(e.message.starts_with("malformed JSON"), "{e}");
        let e =
            Scenario::parse(&GOOD.replace("[1, 1, 1], [1", "[1, \"x\", 1], [1"), None).unwrap_err();
        assert_eq!(e.field, "actions[0][1]");
    }
}
