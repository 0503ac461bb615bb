//! The learner's memory stays flat over a long run (issue 21): after many cycles at paper scale
//! it holds about what a fresh process restored from its checkpoint holds.
//!
//! Each measurement runs in a process of its own (this test binary again, this one test, a
//! phase named in the environment): the other unit tests of the crate share the test process
//! and would blur its resident memory.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use imagine_common::config::Config;
use imagine_common::wire::{GoalBook, GoalEntry};
use imagine_env::grammar::{Split, catalog};

use crate::learner::{EpochStats, Learner};
use crate::record::EvalOutcome;
use crate::replay::noisy_playground_episodes;

/// The phase a child process runs (`long` or `fresh`); unset in the parent.
const PHASE: &str = "IMAGINE_MEMORY_TEST_PHASE";
/// The run directory the children share.
const RUN_DIR: &str = "IMAGINE_MEMORY_TEST_DIR";
/// Cycles the long-running process does after its first (each with the paper's 50 updates of
/// 6 × 256 transitions and a checkpoint: one cycle per epoch, the epoch-end path every cycle).
const CYCLES: u64 = 6;
/// How long one child may take, with a wide margin over the test's times on a busy 2-core
/// machine (those and the figures below: docs/results.md#learner-memory-2026-12-24).
const CHILD_DEADLINE: Duration = Duration::from_secs(600);

/// What a child measured after each of its cycles (or checkpoints), in MiB: resident memory and
/// glibc's bytes in use; and its peak resident memory at the end.
#[derive(Debug, Default, Serialize, Deserialize)]
struct Report {
    rss: Vec<f64>,
    heap: Vec<f64>,
    peak: f64,
}

impl Report {
    fn measure(&mut self) {
        let (rss, peak) = imagine_common::logging::resident_mib().expect("/proc/self/status");
        self.rss.push(rss);
        self.heap.push(heap_in_use_mib());
        self.peak = peak;
    }
}

/// The bytes glibc's malloc has handed out and not got back, over all arenas (MiB).
fn heap_in_use_mib() -> f64 {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallinfo2 only reads the allocator's counters.
        let m = unsafe { libc::mallinfo2() };
        (m.uordblks + m.hblkhd) as f64 / (1 << 20) as f64
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        f64::NAN
    }
}

/// The paper's config (deploy/presets/paper.toml).
fn paper_preset() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/presets/paper.toml");
    Config::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The paper's config, one cycle per epoch.
fn paper_config() -> Config {
    let mut cfg = paper_preset();
    cfg.run.cycles_per_epoch = 1;
    cfg
}

/// The known train goals as the reward-trainer would publish them, so hindsight scores its
/// 50 candidates per transition as in a run.
fn give_goal_book(l: &mut Learner) {
    let c = catalog();
    let texts: Vec<&str> = c.ids(Split::Train).map(|id| c.text(id)).collect();
    let goals: Vec<GoalEntry> = texts
        .iter()
        .zip(l.trainer.scorer.embed(&texts))
        .enumerate()
        .map(|(id, (text, embedding))| GoalEntry {
            id: id as u32,
            text: text.to_string(),
            imagined: false,
            embedding,
        })
        .collect();
    l.trainer.book_ids = goals.iter().map(|g| (g.text.clone(), g.id)).collect();
    l.trainer.book = GoalBook {
        version: 1,
        reward_version: 0,
        goals,
    };
    // Feedback from the social partner: the episodes are listed under their descriptions.
    l.trainer.status.sp_present = true;
}

/// One cycle as the lock-step schedule runs it, without the actors: store a cycle of
/// episodes, the cycle's updates, the policy bytes it would publish; then the epoch's end
/// (one cycle per epoch) and its checkpoint.
fn cycle(l: &mut Learner) {
    let episodes = noisy_playground_episodes(l.cfg.run.episodes_per_cycle());
    // The reward-trainer's report of the cycle, as exhaustive feedback lists it: every train
    // description of each episode (lock-step reads it for this very cycle).
    let c = catalog();
    l.trainer.status.feedback = episodes
        .iter()
        .map(|m| {
            m.description_ids()
                .filter(|&d| c.split(d) == Split::Train)
                .map(|d| d.0)
                .collect()
        })
        .collect();
    l.store_cycle(&episodes).expect("episodes store");
    drop(episodes);
    l.train_cycle(|_| Ok(())).expect("the cycle's updates");
    l.c.policy_version += 1;
    drop(l.ddpg.actor_bytes().expect("policy bytes"));
    l.c.cycle += 1;
    close_epoch(l);
    l.stats = EpochStats::default();
    l.mark_boundary();
    crate::checkpoint::save(l).expect("checkpoint written");
}

/// Close the current epoch as `end_epoch` does without an evaluation: its metrics row (a
/// resumed learner refuses a checkpoint whose epochs have no rows), then the next epoch.
fn close_epoch(l: &mut Learner) {
    let epoch = l.c.epoch;
    l.c.epoch += 1;
    l.record(epoch, &EvalOutcome::none(), 0.0)
        .expect("the epoch's row written");
}

/// A child: `long` starts the run and does 1 + CYCLES cycles, `fresh` resumes it from the
/// checkpoint and does one; `full` writes a checkpoint of a full run's replay, `full-restored`
/// restores it and writes the next. Prints its [`Report`] on one line.
fn child(phase: &str, dir: &Path) {
    crate::gemm_threads();
    let full = phase.starts_with("full");
    let cfg = if full { paper_preset() } else { paper_config() };
    let mut l = Learner::new(cfg, dir).expect("learner starts");
    let mut report = Report::default();
    match phase {
        "full" => {
            fill_full_replay(&mut l);
            crate::checkpoint::save(&l).expect("checkpoint written");
            report.measure();
        }
        "full-restored" => {
            l.c.cycle += 1;
            l.mark_boundary();
            crate::checkpoint::save(&l).expect("checkpoint written");
            report.measure();
        }
        "long" | "fresh" => {
            if phase == "long" {
                // Updates start at `policy.first_update_epoch` (1): skip the update-free epoch 0.
                while l.c.epoch < l.cfg.policy.first_update_epoch {
                    close_epoch(&mut l);
                }
            }
            give_goal_book(&mut l);
            let cycles = if phase == "long" { 1 + CYCLES } else { 1 };
            for _ in 0..cycles {
                cycle(&mut l);
                report.measure();
            }
        }
        other => panic!("{PHASE}={other}: not a phase of this test"),
    }
    println!(
        "memory-report {}",
        serde_json::to_string(&report).expect("a report serialises")
    );
}

/// The replay at the end of a full run, `run.epochs` × 600 episodes over the shards (16,700 each
/// in the paper's config), each listed under 20 goals (as benches/replay_footprint.rs), with
/// the counters of that point.
fn fill_full_replay(l: &mut Learner) {
    let run = &l.cfg.run;
    let per_shard = run.epochs * run.episodes_per_epoch() / l.shards.len() as u64;
    let (epochs, cycles_per_epoch) = (run.epochs, run.cycles_per_epoch);
    while l.c.epoch < epochs - 1 {
        close_epoch(l);
    }
    l.c.cycle = l.c.epoch * cycles_per_epoch;
    let msgs = noisy_playground_episodes(256);
    for (s, shard) in l.shards.iter_mut().enumerate() {
        for e in 0..per_shard as usize {
            let reached: Vec<u32> = (0..20)
                .map(|k| ((e * 7 + k * 13 + s) % 250) as u32)
                .collect();
            shard
                .add_episode(&msgs[(e + s) % msgs.len()], &reached)
                .expect("a valid episode");
        }
    }
    l.mark_boundary();
}

/// Test `test` of this module run as its two children, one after the other, on one run
/// directory (removed afterwards).
fn run_children(test: &str, phases: [&str; 2]) -> [Report; 2] {
    let module = module_path!().split_once("::").expect("crate::module").1;
    let name = format!("{module}::{test}");
    let dir = std::env::temp_dir().join(format!("imagine-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let reports = phases.map(|phase| run_child(phase, &dir, &name));
    let _ = std::fs::remove_dir_all(&dir);
    reports
}

/// This test binary, running only this test, as child `phase` on `dir`.
fn run_child(phase: &str, dir: &Path, name: &str) -> Report {
    let exe = std::env::current_exe().expect("the test binary");
    let child = Command::new(exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(PHASE, phase)
        .env(RUN_DIR, dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the test binary starts");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(child.wait_with_output()));
    let out = match rx.recv_timeout(CHILD_DEADLINE) {
        Ok(out) => out.expect("the child's output"),
        Err(_) => {
            // SAFETY: kill(2) on the child this test started (not yet reaped: its waiter
            // thread is still blocked in wait).
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            panic!("the {phase} child took over {CHILD_DEADLINE:?}");
        }
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        // libtest prints the test's name, then (no newline) what the test prints.
        .find_map(|l| l.split_once("memory-report ").map(|(_, r)| r))
        .unwrap_or_else(|| {
            panic!(
                "the {phase} child ({}) printed no report:\n{stdout}\n{}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            )
        });
    serde_json::from_str(line).expect("a report")
}

/// Over 1 + 6 cycles at paper scale (each: 12 episodes stored, 50 updates of 6 × 256 with
/// hindsight over the train goals, the policy bytes, a checkpoint), the heap the learner uses
/// does not grow and stays within a small bound of what a fresh learner restored from the last
/// checkpoint uses after one cycle; its resident memory stays near that fresh learner's.
///
/// Measured before and after the fix (long: 1 + 6 cycles, fresh: restore + 1 cycle; heap =
/// glibc's bytes in use, RSS = VmRSS after the cycle's checkpoint; the figures:
/// docs/results.md#learner-memory-2026-12-24): before it (each update left burn's 20 parameter
/// graphs behind) the heap grew over the 6 cycles by several MiB and ended above the fresh
/// learner's; after it, it stayed flat and ended below. The heap separates the builds (bounds:
/// 2 MiB). RSS does not, within a test's minutes: the allocator keeps freed tensor buffers on
/// purpose ([`crate::tune_allocator`]), so a process's RSS after a cycle varies by run and
/// cycle, and so does the long process's gap to the fresh one, before the fix and after.
/// The RSS bound (24 MiB) catches growth the heap counters miss (mappings, thread stacks) of
/// more than ≈ 4 MiB per cycle.
#[test]
fn memory_after_many_cycles_stays_near_a_fresh_process() {
    if let Ok(phase) = std::env::var(PHASE) {
        let dir = PathBuf::from(std::env::var_os(RUN_DIR).expect("the run directory"));
        return child(&phase, &dir);
    }
    let [long, fresh] = run_children(
        "memory_after_many_cycles_stays_near_a_fresh_process",
        ["long", "fresh"],
    );
    eprintln!("long: {long:?}\nfresh: {fresh:?}");
    let last = |v: &[f64]| *v.last().expect("a cycle measured");
    let growth = last(&long.heap) - long.heap[0];
    assert!(
        growth < 2.0,
        "the learner's heap grew by {growth:.1} MiB over {CYCLES} cycles: long {long:?}"
    );
    let heap_excess = last(&long.heap) - last(&fresh.heap);
    assert!(
        heap_excess < 2.0,
        "after {} cycles the learner's heap holds {heap_excess:.1} MiB more than a fresh one \
         restored from its checkpoint: long {long:?}, fresh {fresh:?}",
        CYCLES + 1
    );
    let excess = last(&long.rss) - last(&fresh.rss);
    assert!(
        excess < 24.0,
        "after {} cycles the learner holds {:.1} MiB resident, {excess:.1} MiB more than a \
         fresh one restored from its checkpoint ({:.1} MiB): long {long:?}, fresh {fresh:?}",
        CYCLES + 1,
        last(&long.rss),
        last(&fresh.rss)
    );
}

/// A learner restored from the checkpoint of a full run's replay (0.4 GB) holds, after its
/// first checkpoint, what the learner that wrote it held after writing it.
///
/// Before the allocator was trimmed after a restore and a checkpoint, the restored learner held
/// far more than the original (the checkpoint's transients landed in the free heap the restore
/// left, and stayed); now about as much (the figures:
/// docs/results.md#learner-memory-2026-12-24). Bound: 64 MiB. Both peak well above what they
/// hold while the checkpoint is encoded.
#[test]
fn restored_learner_holds_what_the_original_held() {
    if let Ok(phase) = std::env::var(PHASE) {
        let dir = PathBuf::from(std::env::var_os(RUN_DIR).expect("the run directory"));
        return child(&phase, &dir);
    }
    let [original, restored] = run_children(
        "restored_learner_holds_what_the_original_held",
        ["full", "full-restored"],
    );
    eprintln!("original: {original:?}\nrestored: {restored:?}");
    let excess = restored.rss[0] - original.rss[0];
    assert!(
        excess < 64.0,
        "restored from a full run's checkpoint, the learner holds {:.0} MiB after its first \
         checkpoint, {excess:.0} MiB more than the one that wrote it ({:.0} MiB)",
        restored.rss[0],
        original.rss[0]
    );
}
