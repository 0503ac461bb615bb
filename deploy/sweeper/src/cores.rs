//! Core sets for local runs: the cores this process may use, cut into one set per concurrent
//! run, and the affinity mask a launcher starts with.
//!
//! The mask is inherited by the launcher and every role it starts, and the learner sizes its
//! thread pool from `std::thread::available_parallelism()`, which on Linux follows the mask
//! (`sched_getaffinity`), so a run on a set of `k` cores behaves as on a `k`-core machine.

/// The CPUs this process may run on (its affinity mask), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            let n = std::thread::available_parallelism().map_or(1, |n| n.get());
            return (0..n).collect();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// Cut `cpus` into `slots` sets of `per_run` CPUs each, in order. When one run needs more
/// CPUs than there are, the only set is all of them.
pub fn partition(cpus: &[usize], per_run: usize, slots: usize) -> Vec<Vec<usize>> {
    let per_run = per_run.max(1);
    if per_run >= cpus.len() {
        return vec![cpus.to_vec()];
    }
    cpus.chunks_exact(per_run)
        .take(slots.max(1))
        .map(<[usize]>::to_vec)
        .collect()
}

/// How many runs at once: the CPUs divided by the CPUs per run (at least 1), capped by
/// `limit` when one is given.
pub fn slots(n_cpus: usize, per_run: usize, limit: Option<usize>) -> usize {
    let fit = (n_cpus / per_run.max(1)).max(1);
    limit.map_or(fit, |l| l.clamp(1, fit))
}

/// `0-3,6` style list (what `taskset -c` and /proc's `Cpus_allowed_list` write).
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let start = cpus[i];
        let mut end = start;
        while i + 1 < cpus.len() && cpus[i + 1] == end + 1 {
            i += 1;
            end = cpus[i];
        }
        out.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    out.join(",")
}

/// An affinity mask ready for [`apply`] (built before fork: nothing may allocate after it).
#[derive(Clone, Copy)]
pub struct Mask(libc::cpu_set_t);

impl Mask {
    /// The mask of `cpus`.
    pub fn of(cpus: &[usize]) -> Mask {
        // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET only writes inside it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                libc::CPU_SET(c, &mut set);
            }
            Mask(set)
        }
    }

    /// Restrict the calling process (and what it starts later) to the mask. Async-signal-safe:
    /// one system call, so it may run between fork and exec.
    pub fn apply(&self) -> std::io::Result<()> {
        // SAFETY: the set lives in self for the duration of the call.
        let rc =
            unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_sets_partition_the_cpus() {
        let cpus: Vec<usize> = (0..8).collect();
        assert_eq!(slots(8, 2, None), 4);
        assert_eq!(
            partition(&cpus, 2, 4),
            vec![vec![0, 1], vec![2, 3], vec![4, 5], vec![6, 7]]
        );
        assert_eq!(slots(8, 3, None), 2);
        assert_eq!(partition(&cpus, 3, 2), vec![vec![0, 1, 2], vec![3, 4, 5]]);
        assert_eq!(slots(8, 1, Some(3)), 3);
        assert_eq!(partition(&cpus, 1, 3), vec![vec![0], vec![1], vec![2]]);
        // More cores per run than there are: one run at a time, on all of them.
        assert_eq!(slots(2, 4, None), 1);
        assert_eq!(partition(&[0, 1], 4, 1), vec![vec![0, 1]]);
        // A limit above what fits is cut to what fits; 0 means 1.
        assert_eq!(slots(4, 2, Some(9)), 2);
        assert_eq!(slots(4, 2, Some(0)), 1);
        // The sets follow the mask this process has, gaps included.
        assert_eq!(partition(&[1, 3, 5, 7], 2, 2), vec![vec![1, 3], vec![5, 7]]);
    }

    #[test]
    fn cpu_lists() {
        assert_eq!(cpu_list(&[0, 1, 2, 3, 6]), "0-3,6");
        assert_eq!(cpu_list(&[1]), "1");
        assert_eq!(cpu_list(&[1, 3, 4]), "1,3-4");
        assert_eq!(cpu_list(&[]), "");
    }

    #[test]
    fn the_mask_of_this_process_is_read() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        assert_eq!(
            cpus.len(),
            std::thread::available_parallelism().unwrap().get(),
            "available_parallelism follows the affinity mask"
        );
    }

    #[test]
    fn a_child_started_with_a_mask_sees_only_those_cpus() {
        use std::os::unix::process::CommandExt;
        let cpus = allowed_cpus();
        let one = Mask::of(&cpus[..1]);
        let mut cmd = std::process::Command::new("sh");
        cmd.args(["-c", "grep Cpus_allowed_list /proc/self/status; nproc"]);
        // SAFETY: one system call between fork and exec.
        unsafe {
            cmd.pre_exec(move || one.apply());
        }
        let out = cmd.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap().split_whitespace().last().unwrap(),
            cpus[0].to_string()
        );
        assert_eq!(lines.next().unwrap(), "1", "nproc follows the mask");
    }
}
