//! The role processes of a run: their binaries, their names in files and lines, and the
//! arguments the launcher gives each of them.

use std::fmt;

/// One supervised process of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// `imagine-learner`.
    Learner,
    /// `imagine-reward-trainer serve`.
    Trainer,
    /// `imagine-actor --actor k`.
    Actor(u32),
}

impl Role {
    /// The binary that runs this role.
    pub const fn binary(self) -> &'static str {
        match self {
            Role::Learner => "imagine-learner",
            Role::Trainer => "imagine-reward-trainer",
            Role::Actor(_) => "imagine-actor",
        }
    }

    /// The subcommand the launcher runs the binary with (the reward-trainer's [`SERVE`]).
    pub const fn subcommand(self) -> Option<&'static str> {
        match self {
            Role::Trainer => Some(SERVE),
            Role::Learner | Role::Actor(_) => None,
        }
    }

    /// Its kind's name: `learner`, `reward-trainer`, `actor` (its TensorBoard directory).
    pub const fn name(self) -> &'static str {
        match self {
            Role::Learner => "learner",
            Role::Trainer => "reward-trainer",
            Role::Actor(_) => "actor",
        }
    }

    /// The stem of its files under `logs/` (`learner-0`, `reward-trainer-0`, `actor-3`).
    pub fn stem(self) -> String {
        match self {
            Role::Learner | Role::Trainer => format!("{}-0", self.name()),
            Role::Actor(k) => format!("{}-{k}", self.name()),
        }
    }

    /// The learner and the reward-trainer restart together; this is the other one.
    pub const fn partner(self) -> Option<Role> {
        match self {
            Role::Learner => Some(Role::Trainer),
            Role::Trainer => Some(Role::Learner),
            Role::Actor(_) => None,
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Role::Actor(k) => write!(f, "{} {k}", self.name()),
            r => f.write_str(r.name()),
        }
    }
}

/// The reward-trainer's subcommand that serves a run.
pub const SERVE: &str = "serve";

/// The long options (without `--`) the launcher gives every role, and the actor's index.
pub mod arg {
    /// The run id (namespaces shared memory).
    pub const RUN_ID: &str = "run-id";
    /// The run directory.
    pub const RUN_DIR: &str = "run-dir";
    /// The run's resolved `config.toml`.
    pub const CONFIG: &str = "config";
    /// This launch's token ([`super::launch_token`]).
    pub const LAUNCH: &str = "launch";
    /// The actor's index.
    pub const ACTOR: &str = "actor";
    /// The only argument of the question "which build are you?": every role binary and
    /// `imagine-config` answer it with their wire schema (16 hex digits) and exit 0.
    pub const WIRE_SCHEMA: &str = "wire-schema";
}

/// A launch token as the launcher writes it on a role's command line: 16 hex digits.
pub fn launch_token(token: u64) -> String {
    format!("{token:016x}")
}

/// A launch token as a role reads it: 1–16 hex digits.
pub fn parse_launch_token(s: &str) -> Result<u64, String> {
    u64::from_str_radix(s, 16).map_err(|e| format!("{s:?}: not a launch token (hex): {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_files() {
        assert_eq!(Role::Actor(3).to_string(), "actor 3");
        assert_eq!(Role::Actor(3).stem(), "actor-3");
        assert_eq!(Role::Trainer.stem(), "reward-trainer-0");
        assert_eq!(Role::Learner.stem(), "learner-0");
        assert_eq!(Role::Trainer.to_string(), "reward-trainer");
        assert_eq!(Role::Learner.partner(), Some(Role::Trainer));
        assert_eq!(Role::Actor(0).partner(), None);
        assert_eq!(Role::Trainer.subcommand(), Some("serve"));
        assert!(Role::Actor(1).binary().ends_with(Role::Actor(1).name()));
    }

    #[test]
    fn launch_tokens_round_trip() {
        for t in [1u64, 255, u64::MAX] {
            let s = launch_token(t);
            assert_eq!(s.len(), 16);
            assert_eq!(parse_launch_token(&s), Ok(t));
        }
        assert_eq!(parse_launch_token("00ff"), Ok(255));
        assert!(parse_launch_token("xyz").is_err());
    }
}
