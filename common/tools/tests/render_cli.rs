//! `playground render` end to end: a scenario file in, PNG frames and a GIF out; bad input is
//! one line on stderr and exit code 2.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario(first_type: &str) -> String {
    let actions: Vec<String> = (0..50)
        .map(|t| {
            let grip = if t >= 3 { 1.0 } else { -1.0 };
            format!("[0.5, -0.3, {grip}]")
        })
        .collect();
    format!(
        r#"{{"objects": [
            {{"type": "{first_type}", "color": "red", "rgb": [0.665, 0.025, 0.015], "size": 0.25, "position": [0.2, -0.1]}},
            {{"type": "water", "color": "blue", "rgb": [0.071, 0.128, 0.85], "size": 0.22, "position": [-0.6, 0.5]}},
            {{"type": "rose", "color": "green", "rgb": [0.05, 0.5, 0.05], "size": 0.28, "position": [0.6, 0.7]}}],
          "actions": [{}]}}"#,
        actions.join(", ")
    )
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imagine-render-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn playground(args: &[&Path]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_playground"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn render_writes_frames_and_gif() {
    let d = tmp("ok");
    let f = d.join("scenario.json");
    std::fs::write(&f, scenario("dog")).unwrap();
    let out = d.join("out");
    let o = playground(&[
        Path::new("render"),
        &f,
        Path::new("--out"),
        &out,
        Path::new("--size"),
        Path::new("200"),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("episode.gif"), "{stdout}");
    for t in 0..=50 {
        assert!(out.join(format!("frame_{t:03}.png")).is_file(), "frame {t}");
    }
    let gif = std::fs::read(out.join("episode.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    assert_eq!(u16::from_le_bytes([gif[6], gif[7]]), 200);

    let out2 = d.join("gif_only");
    let o = playground(&[
        Path::new("render"),
        &f,
        Path::new("--out"),
        &out2,
        Path::new("--no-frames"),
    ]);
    assert_eq!(o.status.code(), Some(0));
    let names: Vec<_> = std::fs::read_dir(&out2)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("episode.gif")]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let d = tmp("bad");
    let f = d.join("scenario.json");
    std::fs::write(&f, scenario("unicorn")).unwrap();
    let out = d.join("out");
    let o = playground(&[Path::new("render"), &f, Path::new("--out"), &out]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.starts_with("playground: ") && err.contains("objects[0].type"),
        "{err}"
    );
    assert!(!out.exists());

    std::fs::write(&f, scenario("dog")).unwrap();
    let o = playground(&[
        Path::new("render"),
        &f,
        Path::new("--out"),
        &out,
        Path::new("--size"),
        Path::new("10"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("playground: size:"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}
