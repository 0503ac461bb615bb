//! The role processes and what their exit statuses mean to the launcher
//! (docs/processes.md, "The roles' exit statuses").

use std::fmt;

use imagine_contract::status::RoleStatus;

pub use imagine_contract::roles::Role;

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
                match RoleStatus::from_code(s) {
                    // The statuses a reader needs named (0 and 1 say it themselves).
                    Some(
                        n @ (RoleStatus::Refused
                        | RoleStatus::Stopped
                        | RoleStatus::Deadline
                        | RoleStatus::Disk),
                    ) => write!(f, ", {}", n.name()),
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
    let Exit::Status(code) = exit else {
        // A death by a signal.
        return Verdict::Restart;
    };
    match RoleStatus::from_code(code) {
        Some(RoleStatus::Finished) => Verdict::Finished,
        Some(RoleStatus::Refused) => Verdict::Refused,
        Some(RoleStatus::Disk) => Verdict::Disk,
        // A STOPPED nobody asked for is a crash; a DEADLINE resumes from the checkpoint too.
        Some(RoleStatus::Crash | RoleStatus::Stopped | RoleStatus::Deadline) => Verdict::Restart,
        // Statuses outside the table (a panic's 101).
        None => Verdict::Restart,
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
}
