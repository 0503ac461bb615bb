//! The role processes and what their exit statuses mean to the launcher
//! (docs/processes.md, "The roles' exit statuses").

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
    pub fn binary(self) -> &'static str {
        match self {
            Role::Learner => "imagine-learner",
            Role::Trainer => "imagine-reward-trainer",
            Role::Actor(_) => "imagine-actor",
        }
    }

    /// The stem of its files under `logs/` (`learner-0`, `reward-trainer-0`, `actor-3`).
    pub fn stem(self) -> String {
        match self {
            Role::Learner => "learner-0".into(),
            Role::Trainer => "reward-trainer-0".into(),
            Role::Actor(k) => format!("actor-{k}"),
        }
    }

    /// The learner and the reward-trainer restart together; this is the other one.
    pub fn partner(self) -> Option<Role> {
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
            Role::Learner => f.write_str("learner"),
            Role::Trainer => f.write_str("reward-trainer"),
            Role::Actor(k) => write!(f, "actor {k}"),
        }
    }
}

/// The roles' exit statuses (`imagine_common::exit`).
pub mod status {
    /// Learner: every epoch done; actor / reward-trainer: told to stop after the last epoch.
    pub const FINISHED: i32 = 0;
    /// An unexpected error.
    pub const CRASH: i32 = 1;
    /// Starting again would fail the same way (bad input, corrupted checkpoint).
    pub const REFUSED: i32 = 2;
    /// Stopped by SIGTERM/SIGINT before the end.
    pub const STOPPED: i32 = 3;
    /// A wait for a peer passed its deadline.
    pub const DEADLINE: i32 = 4;
    /// Writing under the run directory failed.
    pub const DISK: i32 = 5;
}

/// How a process ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// It exited with this status.
    Status(i32),
    /// A signal killed it.
    Signal(i32),
}

impl Exit {
    /// Decode a `waitpid` status.
    pub fn from_wait(status: libc::c_int) -> Exit {
        if libc::WIFSIGNALED(status) {
            Exit::Signal(libc::WTERMSIG(status))
        } else {
            Exit::Status(libc::WEXITSTATUS(status))
        }
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Exit::Status(s) => {
                write!(f, "status {s}")?;
                match s {
                    status::REFUSED => f.write_str(", refused"),
                    status::STOPPED => f.write_str(", stopped"),
                    status::DEADLINE => f.write_str(", deadline"),
                    status::DISK => f.write_str(", disk"),
                    _ => Ok(()),
                }
            }
            Exit::Signal(s) => write!(f, "killed by {}", signal_name(s)),
        }
    }
}

/// What the launcher does about an exit it did not ask for (the contract's table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Status 0: the learner ends the run; another role is done if the run is.
    Finished,
    /// Restart (within the budget): a crash, a deadline, a stop nobody asked for, a signal.
    Restart,
    /// Stop the run, exit 2: starting again would fail the same way.
    Refused,
    /// Stop the run, exit 2: the run directory cannot be written.
    Disk,
}

/// The verdict on an exit the launcher did not cause.
pub fn verdict(exit: Exit) -> Verdict {
    match exit {
        Exit::Status(status::FINISHED) => Verdict::Finished,
        Exit::Status(status::REFUSED) => Verdict::Refused,
        Exit::Status(status::DISK) => Verdict::Disk,
        // A STOPPED nobody asked for is a crash; a DEADLINE resumes from the checkpoint too.
        Exit::Status(status::CRASH | status::STOPPED | status::DEADLINE) => Verdict::Restart,
        // Statuses outside the table (a panic's 101) and deaths by a signal.
        Exit::Status(_) | Exit::Signal(_) => Verdict::Restart,
    }
}

/// `SIGTERM`-style names for the signals a launch meets.
pub fn signal_name(sig: i32) -> String {
    let name = match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        libc::SIGCHLD => "SIGCHLD",
        _ => return format!("signal {sig}"),
    };
    name.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contracts_table() {
        assert_eq!(verdict(Exit::Status(0)), Verdict::Finished);
        assert_eq!(verdict(Exit::Status(1)), Verdict::Restart);
        assert_eq!(verdict(Exit::Status(2)), Verdict::Refused);
        // A stop the launcher did not ask for is a crash.
        assert_eq!(verdict(Exit::Status(3)), Verdict::Restart);
        assert_eq!(verdict(Exit::Status(4)), Verdict::Restart);
        assert_eq!(verdict(Exit::Status(5)), Verdict::Disk);
        assert_eq!(verdict(Exit::Status(101)), Verdict::Restart);
        assert_eq!(verdict(Exit::Signal(libc::SIGKILL)), Verdict::Restart);
    }

    #[test]
    fn wait_statuses_decode() {
        // Encodings of <sys/wait.h>: exit status in bits 8..16, signal in the low 7 bits.
        assert_eq!(Exit::from_wait(3 << 8), Exit::Status(3));
        assert_eq!(Exit::from_wait(libc::SIGKILL), Exit::Signal(libc::SIGKILL));
        assert_eq!(Exit::Status(1).to_string(), "status 1");
        assert_eq!(Exit::Status(3).to_string(), "status 3, stopped");
        assert_eq!(Exit::Signal(9).to_string(), "killed by SIGKILL");
    }

    #[test]
    fn names_and_files() {
        assert_eq!(Role::Actor(3).to_string(), "actor 3");
        assert_eq!(Role::Actor(3).stem(), "actor-3");
        assert_eq!(Role::Trainer.stem(), "reward-trainer-0");
        assert_eq!(Role::Learner.partner(), Some(Role::Trainer));
        assert_eq!(Role::Actor(0).partner(), None);
    }
}
