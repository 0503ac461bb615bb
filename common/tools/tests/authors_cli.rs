//! `playground evaluate`, `convert-authors` and `render` with a trained agent, end to end.

use std::path::PathBuf;
use std::process::{Command, Output};

use imagine_env::reference_data::shared_file;

fn ckpt() -> String {
    shared_file("data/authors_checkpoint")
        .expect("authors checkpoint")
        .display()
        .to_string()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imagine-authors-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn playground(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_playground"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn user_error(o: &Output) -> String {
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.starts_with("playground: "), "{err}");
    err
}

#[test]
fn evaluate_via_authors_and_converted_checkpoints_agree() {
    let d = tmp("eval");
    let ours = d.join("ours");
    let (j1, j2) = (d.join("a.json"), d.join("b.json"));
    let ours_s = ours.display().to_string();
    let ck = ckpt();
    ok(&playground(&[
        "convert-authors",
        "--authors-checkpoint",
        &ck,
        "--out",
        &ours_s,
    ]));
    assert!(ours.join("actor.bpk").is_file() && ours.join("reward.bpk").is_file());
    let common = ["--train-episodes", "1", "--test-episodes", "1", "--quiet"];
    let mut a = vec!["evaluate", "--authors-checkpoint", &ck, "--json"];
    let j1s = j1.display().to_string();
    a.push(&j1s);
    a.extend(common);
    let out = ok(&playground(&a));
    assert!(
        out.contains("SR train") && out.contains("test by type"),
        "{out}"
    );
    let j2s = j2.display().to_string();
    let mut b = vec!["evaluate", "--checkpoint", &ours_s, "--json", &j2s];
    b.extend(common);
    ok(&playground(&b));
    let r1: serde_json::Value = serde_json::from_slice(&std::fs::read(&j1).unwrap()).unwrap();
    let r2: serde_json::Value = serde_json::from_slice(&std::fs::read(&j2).unwrap()).unwrap();
    for k in [
        "sr_train",
        "sr_test",
        "sr_train_by_predicate",
        "sr_test_by_type",
        "per_goal",
    ] {
        assert!(!r1[k].is_null(), "{k}");
        assert_eq!(r1[k], r2[k], "{k}");
    }
    assert_eq!(r1["per_goal"].as_object().unwrap().len(), 255);
    for p in ["Go", "Grasp", "Grow"] {
        assert!(r1["sr_train_by_predicate"][p].is_f64());
    }
    for t in ["1", "2", "3", "4", "5"] {
        assert!(r1["sr_test_by_type"][t].is_f64());
    }
    assert!(r1["episodes_per_second"].as_f64().unwrap() > 0.0);
    assert!(r1["sr_train"].as_f64().unwrap() > 0.8);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn render_an_agent_episode() {
    let d = tmp("render");
    let out = d.join("out");
    let out_s = out.display().to_string();
    let ck = ckpt();
    let stdout = ok(&playground(&[
        "render",
        "--authors-checkpoint",
        &ck,
        "--goal",
        "Grasp any cat",
        "--out",
        &out_s,
        "--size",
        "160",
    ]));
    assert!(stdout.contains("episode.gif"), "{stdout}");
    assert!(out.join("frame_050.png").is_file());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_sources_are_one_line_errors() {
    let ck = ckpt();
    let e = user_error(&playground(&["evaluate"]));
    assert!(
        e.contains("exactly one of --authors-checkpoint and --checkpoint"),
        "{e}"
    );
    let e = user_error(&playground(&[
        "evaluate",
        "--authors-checkpoint",
        &ck,
        "--checkpoint",
        &ck,
    ]));
    assert!(e.contains("exactly one"), "{e}");
    let e = user_error(&playground(&["render", "--out", "/tmp/x"]));
    assert!(
        e.contains("exactly one of FILE, --authors-checkpoint, --checkpoint"),
        "{e}"
    );
    let e = user_error(&playground(&[
        "render",
        "--authors-checkpoint",
        &ck,
        "--out",
        "/tmp/x",
    ]));
    assert!(e.contains("--goal is required"), "{e}");
    let e = user_error(&playground(&[
        "render",
        "--authors-checkpoint",
        &ck,
        "--goal",
        "Fly to the moon",
        "--out",
        "/tmp/x",
    ]));
    assert!(e.contains("goal:"), "{e}");
    let e = user_error(&playground(&[
        "evaluate",
        "--checkpoint",
        "/nonexistent/ckpt",
    ]));
    assert!(e.contains("no actor.bpk"), "{e}");
    let e = user_error(&playground(&[
        "evaluate",
        "--authors-checkpoint",
        "/nonexistent/ckpt",
    ]));
    assert!(e.contains("reference.json"), "{e}");
}
