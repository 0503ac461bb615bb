//! Combinations the system cannot run faithfully are refused before anything starts: the
//! free-running schedule with the one-positive-one-negative social partner (the free-running
//! learner could only apply exhaustive feedback) ends with exit 2, one line naming the key,
//! and no run directory.

use imagine_e2e::launch;

#[test]
fn free_running_with_one_positive_one_negative_feedback_is_refused() {
    let run = format!("e2e-eval-fr-1pos1neg-{}", std::process::id());
    let out = launch(
        &run,
        &[
            "--preset",
            "sp-one-pos-one-neg",
            "--free-running",
            "--epochs",
            "1",
        ],
    );
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    let lines: Vec<&str> = out.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{}", out.stderr);
    assert!(
        lines[0].contains(
            "social_partner.feedback: \"one_pos_one_neg\" needs run.schedule = \"lock_step\""
        ),
        "{}",
        out.stderr
    );
    assert!(
        !out.dir.exists(),
        "a refused run left {}",
        out.dir.display()
    );
}
