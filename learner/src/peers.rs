//! Actors that do not answer. A wait for episodes or evaluation results that passes its
//! deadline names the actors that still owe work (slot or job `k` is actor `k mod N`'s) and
//! kills them: a frozen process (SIGSTOP, a debugger, stuck in the kernel) never exits on its
//! own, so its launcher would never replace it, and restarting the learner instead would meet
//! the same frozen actor again. The launcher restarts a killed actor like any crashed one
//! (within the actors' budget); the new one runs the current order again, and the learner
//! waits once more before it gives up (exit 4) — docs/processes.md, "Waits and frozen
//! processes".

use std::collections::BTreeSet;

use imagine_common::exit::RoleError;

use crate::learner::Learner;

impl Learner {
    /// Kill every actor of `owing` (actor indices) so that the launcher starts it again, after
    /// `what` did not arrive within `seconds`. Fails, naming them, when one of them cannot be
    /// found among the launcher's children.
    pub(crate) fn replace_actors(
        &self,
        owing: &BTreeSet<u32>,
        what: &str,
        seconds: f64,
    ) -> Result<(), RoleError> {
        for &k in owing {
            let Some(pid) = imagine_common::role::sibling_actor(self.paths.root(), k) else {
                return Err(RoleError::Deadline(format!(
                    "no {what} within {seconds:.0} s: actor {k} owes its part and is not \
                     among the launcher's processes"
                )));
            };
            tracing::error!(
                actor = k,
                pid,
                "actor {k} (pid {pid}) sent nothing of {what} within {seconds:.0} s: killing it \
                 so that the launcher starts it again"
            );
            // SAFETY: kill(2) on a pid just read from /proc (a child of our launcher running
            // actor k of this run); SIGKILL also ends a stopped process.
            if unsafe { libc::kill(pid, libc::SIGKILL) } != 0 {
                let e = std::io::Error::last_os_error();
                tracing::warn!(actor = k, pid, "kill: {e} (it may have exited already)");
            }
        }
        Ok(())
    }
}

/// The actors that owe the items of `done` that are false: item `k` belongs to actor `k mod
/// actors` (the orders' rule, `imagine-actor`'s inbox).
pub(crate) fn owing(done: impl IntoIterator<Item = bool>, actors: usize) -> BTreeSet<u32> {
    done.into_iter()
        .enumerate()
        .filter(|(_, d)| !d)
        .map(|(k, _)| (k % actors) as u32)
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_actors_that_owe_are_those_of_the_missing_items() {
        let done = [true, false, true, true, false, true];
        assert_eq!(super::owing(done, 3).into_iter().collect::<Vec<_>>(), [1]);
        assert_eq!(
            super::owing(done, 2).into_iter().collect::<Vec<_>>(),
            [0, 1]
        );
        assert!(super::owing([true; 4], 2).is_empty());
    }
}
