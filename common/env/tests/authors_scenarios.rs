//! Every scenario the authors' Playground produced must replay to the same final observation
//! (to 1e-6) and the same train / test / extra description sets.

use imagine_env::grammar::Split;
use imagine_env::reference_data::shared_file;
use imagine_env::scenario::Scenario;

#[test]
fn all_reference_scenarios_replay_exactly() {
    let path = shared_file("data/playground_scenarios_sample.jsonl").expect("reference data");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut n = 0;
    let mut worst = 0.0f64;
    let mut failures = Vec::new();
    for (line_no, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let id = v["id"].as_u64().unwrap();
        let s = Scenario::from_value(&v, Some(50))
            .unwrap_or_else(|e| panic!("line {}: {e}", line_no + 1));
        let r = s.replay().unwrap();
        let floats = |k: &str| -> Vec<f64> {
            v[k].as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        for (key, ours) in [
            ("initial_observation", &r.observations[0]),
            ("final_observation", r.observations.last().unwrap()),
        ] {
            let theirs = floats(key);
            assert_eq!(theirs.len(), 120);
            for (k, (a, b)) in ours.iter().zip(&theirs).enumerate() {
                let d = (a - b).abs();
                worst = worst.max(d);
                if d > 1e-6 {
                    failures.push(format!("scenario {id}: {key}[{k}] ours {a} theirs {b}"));
                }
            }
        }
        for split in [Split::Train, Split::Test, Split::Extra] {
            let theirs: Vec<String> = v["descriptions"][split.name()]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_str().unwrap().to_string())
                .collect();
            let ours = r.descriptions.sorted_strings(split);
            if ours != theirs {
                failures.push(format!(
                    "scenario {id}: {} descriptions differ:\n  ours   {ours:?}\n  theirs {theirs:?}",
                    split.name()
                ));
            }
        }
        n += 1;
    }
    assert_eq!(n, 90, "the reference file has 90 scenarios");
    assert!(
        failures.is_empty(),
        "{} mismatches:\n{}",
        failures.len(),
        failures.join("\n")
    );
    eprintln!("90 scenarios replayed; largest observation difference {worst:e}");
}
