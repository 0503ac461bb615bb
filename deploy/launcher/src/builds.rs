//! One build for every process of a run. Each message between processes carries its build's
//! wire schema, and a process drops every message of another schema (`imagine_common::wire`):
//! a learner rebuilt alone (`cargo build -p imagine-learner`, then `--no-build`) would start,
//! hear nothing from the actors and replace them until its restart budget ran out. So before
//! anything starts, each binary is asked for its schema (`--wire-schema`), and binaries of two
//! builds are refused with one line naming them; before each restart the role's binary is
//! asked again, so a rebuild during the run ends it with that line instead of a restart loop.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use imagine_contract::roles::{Role, arg};

/// The binaries a run starts or asks: `imagine-config` and the three roles.
pub const BINARIES: [&str; 4] = [
    "imagine-config",
    Role::Learner.binary(),
    Role::Trainer.binary(),
    Role::Actor(0).binary(),
];

/// How long one binary may take to answer (it prints a constant and exits).
const ANSWER_DEADLINE: Duration = Duration::from_secs(30);

/// Ask every binary of `bin_dir` for its wire schema; binaries of more than one build (or one
/// that does not answer: a build from before the question existed) are an error naming each.
/// Returns the build's schema.
pub fn check_one_build(bin_dir: &Path) -> Result<String, String> {
    let answers: Vec<(&str, Result<String, String>)> = BINARIES
        .iter()
        .map(|&name| (name, schema_of(&bin_dir.join(name))))
        .collect();
    let first = answers.iter().find_map(|(_, a)| a.as_ref().ok());
    let one_build = answers
        .iter()
        .all(|(_, a)| a.as_ref().ok() == first && first.is_some());
    if let (true, Some(schema)) = (one_build, first) {
        return Ok(schema.clone());
    }
    let each: Vec<String> = answers
        .iter()
        .map(|(name, a)| match a {
            Ok(s) => format!("{name} wire schema {s}"),
            Err(why) => format!("{name} {why}"),
        })
        .collect();
    Err(format!(
        "the binaries in {} come from different builds ({}): build them together \
         (deploy/run_local.sh without --no-build, or cargo build --release --workspace)",
        crate::log::shown(bin_dir),
        each.join(", ")
    ))
}

/// Before a restart: `bin` must still be of the run's build (`schema`). A binary that is gone is
/// left to the start, which names it.
pub fn still_of_the_build(bin: &Path, schema: &str) -> Result<(), String> {
    if !bin.exists() {
        return Ok(());
    }
    match schema_of(bin) {
        Ok(s) if s == schema => Ok(()),
        answer => Err(format!(
            "{} changed during the run ({}; the run's is {schema}): a process of another \
             build cannot talk to the others, so it is not restarted; build while no run is \
             live, then --resume",
            crate::log::shown(bin),
            match answer {
                Ok(s) => format!("now wire schema {s}"),
                Err(why) => format!("it {why}"),
            }
        )),
    }
}

/// One binary's answer: its schema (16 hex digits), or why there is none.
fn schema_of(bin: &Path) -> Result<String, String> {
    let child = Command::new(bin)
        .arg(format!("--{}", arg::WIRE_SCHEMA))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot be started ({e})"))?;
    let pid = child.id();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let out = match rx.recv_timeout(ANSWER_DEADLINE) {
        Ok(out) => out.map_err(|e| format!("did not answer ({e})"))?,
        Err(_) => {
            // SAFETY: kill has no memory effects; the pid is our own unreaped child.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            return Err(format!(
                "did not answer within {} s",
                ANSWER_DEADLINE.as_secs()
            ));
        }
    };
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let is_schema = text.len() == 16 && text.chars().all(|c| c.is_ascii_hexdigit());
    if out.status.success() && is_schema {
        Ok(text)
    } else {
        Err("has no wire schema to tell (built before this check)".to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A stand-in binary answering `--wire-schema` with `answer` (a shell script).
    fn fake(dir: &Path, name: &str, answer: &str) {
        let p = dir.join(name);
        std::fs::write(&p, format!("#!/bin/sh\n{answer}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }

    #[test]
    fn one_build_passes_and_a_mix_is_named_binary_by_binary() {
        let d = tempfile::tempdir().unwrap();
        for name in BINARIES {
            fake(d.path(), name, "echo 0123456789abcdef");
        }
        assert_eq!(check_one_build(d.path()).unwrap(), "0123456789abcdef");
        let actor = d.path().join("imagine-actor");
        still_of_the_build(&actor, "0123456789abcdef").unwrap();
        fake(d.path(), "imagine-actor", "echo fedcba9876543210");
        let e = still_of_the_build(&actor, "0123456789abcdef").unwrap_err();
        assert!(
            e.contains("changed during the run (now wire schema fedcba9876543210"),
            "{e}"
        );
        let e = check_one_build(d.path()).unwrap_err();
        assert!(e.contains("come from different builds"), "{e}");
        assert!(
            e.contains("imagine-learner wire schema 0123456789abcdef"),
            "{e}"
        );
        assert!(
            e.contains("imagine-actor wire schema fedcba9876543210"),
            "{e}"
        );
        // A binary of a build before the question: clap refuses the flag.
        fake(
            d.path(),
            "imagine-actor",
            "echo 'error: unexpected argument' >&2; exit 2",
        );
        let e = check_one_build(d.path()).unwrap_err();
        assert!(
            e.contains("imagine-actor has no wire schema to tell"),
            "{e}"
        );
        std::fs::remove_file(d.path().join("imagine-actor")).unwrap();
        let e = check_one_build(d.path()).unwrap_err();
        assert!(e.contains("imagine-actor cannot be started"), "{e}");
    }
}
