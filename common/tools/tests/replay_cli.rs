//! The `playground replay` command: a scenario round-trips through the binary to the same JSON
//! the library produces, and bad input gives one line naming the field with exit code 2.

use std::process::Command;

use imagine_env::reference_data::shared_file;
use imagine_env::scenario::Scenario;

fn playground() -> Command {
    Command::new(env!("CARGO_BIN_EXE_playground"))
}

#[test]
fn replay_round_trip_and_bad_input() {
    let path = shared_file("data/playground_scenarios_sample.jsonl").unwrap();
    let line = std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .nth(40)
        .unwrap()
        .to_string();
    let dir = std::env::temp_dir().join(format!("imagine-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("s.json");
    std::fs::write(&file, &line).unwrap();
    let out = playground().arg("replay").arg(&file).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let expected = Scenario::parse(&line, Some(50))
        .unwrap()
        .replay()
        .unwrap()
        .to_json();
    assert_eq!(printed, expected);
    let reference: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(printed["descriptions"], reference["descriptions"]);

    for (bad, field) in [
        (
            line.replacen("\"type\": \"", "\"type\": \"x", 1),
            "objects[0].type",
        ),
        (
            line.replacen("\"actions\": [[", "\"actions\": [[0.5], [", 1),
            "actions: expected 50 actions, found 51",
        ),
        ("{\"objects\": ".to_string(), "malformed JSON"),
    ] {
        std::fs::write(&file, bad).unwrap();
        let out = playground().arg("replay").arg(&file).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "one line: {err}");
        assert!(err.contains(field), "{err} should name {field}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
