//! Exit statuses: how a role process ends ([`RoleStatus`], read by the launcher) and how the
//! launcher and the tools around it end ([`ToolStatus`], read by scripts, the sweeper and
//! schedulers). docs/processes.md has the tables.

/// How a role process (actor, learner, reward-trainer) ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RoleStatus {
    /// Learner: every epoch done; actor / reward-trainer: told to stop after the last epoch.
    Finished = 0,
    /// An unexpected error (the launcher restarts it within its budget).
    Crash = 1,
    /// Bad input that a restart would meet again (config, checkpoint, a peer of another build).
    Refused = 2,
    /// Stopped by SIGTERM/SIGINT before the end (the learner checkpointed first).
    Stopped = 3,
    /// A wait for a peer passed its deadline (the launcher restarts from the checkpoint).
    Deadline = 4,
    /// Writing under the run directory failed for good (disk full, read-only).
    Disk = 5,
}

impl RoleStatus {
    /// Every status, by code.
    pub const ALL: [RoleStatus; 6] = [
        RoleStatus::Finished,
        RoleStatus::Crash,
        RoleStatus::Refused,
        RoleStatus::Stopped,
        RoleStatus::Deadline,
        RoleStatus::Disk,
    ];

    /// The process exit code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The status of an exit code, `None` outside the table (a panic's 101).
    pub fn from_code(code: i32) -> Option<RoleStatus> {
        RoleStatus::ALL
            .into_iter()
            .find(|s| i32::from(s.code()) == code)
    }

    /// Its name in the launcher's lines (`status 2, refused`).
    pub const fn name(self) -> &'static str {
        match self {
            RoleStatus::Finished => "finished",
            RoleStatus::Crash => "crash",
            RoleStatus::Refused => "refused",
            RoleStatus::Stopped => "stopped",
            RoleStatus::Deadline => "deadline",
            RoleStatus::Disk => "disk",
        }
    }
}

impl From<RoleStatus> for std::process::ExitCode {
    fn from(s: RoleStatus) -> std::process::ExitCode {
        std::process::ExitCode::from(s.code())
    }
}

/// How the launcher (`deploy/run_local.sh`), `imagine-config`, `deploy/sweep` and
/// `deploy/report` end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ToolStatus {
    /// Done: every epoch of the run (of every run of a sweep), or the tool's work.
    Finished = 0,
    /// Failed: a restart budget ran out, a run of a sweep failed, an output not written.
    Failed = 1,
    /// Refused before or instead of going on: bad input that running again would meet again.
    Refused = 2,
    /// Stopped by a signal before the end; running it again (`--resume`) continues.
    Stopped = 3,
}

impl ToolStatus {
    /// The process exit code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The status of an exit code, `None` outside the table.
    pub fn from_code(code: i32) -> Option<ToolStatus> {
        [
            ToolStatus::Finished,
            ToolStatus::Failed,
            ToolStatus::Refused,
            ToolStatus::Stopped,
        ]
        .into_iter()
        .find(|s| i32::from(s.code()) == code)
    }

    /// Exit the process now with this status (for a refusal already printed).
    pub fn exit(self) -> ! {
        std::process::exit(i32::from(self.code()))
    }
}

impl From<ToolStatus> for std::process::ExitCode {
    fn from(s: ToolStatus) -> std::process::ExitCode {
        std::process::ExitCode::from(s.code())
    }
}

/// The exit code a shell gives a process killed by `signal` (128 + the signal number).
pub const fn killed_by(signal: i32) -> i32 {
    128 + signal
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_the_tables_and_round_trip() {
        let codes: Vec<u8> = RoleStatus::ALL.iter().map(|s| s.code()).collect();
        assert_eq!(codes, [0, 1, 2, 3, 4, 5]);
        for s in RoleStatus::ALL {
            assert_eq!(RoleStatus::from_code(i32::from(s.code())), Some(s));
        }
        assert_eq!(RoleStatus::from_code(101), None);
        assert_eq!(RoleStatus::Refused.name(), "refused");
        assert_eq!(ToolStatus::Refused.code(), RoleStatus::Refused.code());
        assert_eq!(ToolStatus::Stopped.code(), 3);
        assert_eq!(ToolStatus::from_code(1), Some(ToolStatus::Failed));
        assert_eq!(ToolStatus::from_code(4), None);
        assert_eq!(killed_by(libc::SIGTERM), 143);
    }
}
