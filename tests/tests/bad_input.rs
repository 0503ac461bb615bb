//! Bad input never hangs a run and never passes for a success: corrupted, truncated and
//! inconsistent checkpoints refuse the resume with one line naming the files; a NaN in a config
//! is refused before anything starts; malformed messages injected into a live run are dropped
//! (and logged) while the run ends with its uninterrupted metrics; a full disk stops the run
//! with the path named once, without a torn file, a panic or a restart loop; bad run ids and
//! seeds, a run too big for the memory, a runs directory that cannot be written and binaries
//! of two builds are one line and exit 2 before anything is made.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use imagine_common::ipc::{BlobService, Ipc, Wake, wake};
use imagine_common::wire::{BlobKind, EpisodeMsg, GoalBook, GoalEntry, Order, encode};
use imagine_e2e::{
    assert_nothing_left, epochs_written, launch, launch_background, metrics_without_timing,
    relaunch, repo_root, stop_after_epochs, wait_for,
};

const ARGS: [&str; 6] = ["--preset", "smoke", "--actors", "2", "--epochs", "6"];
/// `run.cycles_per_epoch` of the smoke preset (deploy/presets/smoke.toml).
const SMOKE_CYCLES_PER_EPOCH: u64 = 2;

/// The metrics of an uninterrupted 6-epoch smoke run.
fn reference() -> &'static Vec<Vec<String>> {
    static REF: OnceLock<Vec<Vec<String>>> = OnceLock::new();
    REF.get_or_init(|| {
        let out = launch(&format!("e2e-bad-ref-{}", std::process::id()), &ARGS);
        assert!(out.status.success(), "{}", out.stderr);
        let m = metrics_without_timing(&out.dir);
        let _ = std::fs::remove_dir_all(&out.dir);
        m
    })
}

/// A run stopped (SIGTERM to the launcher) after two epochs: a checkpoint to damage.
fn stopped_run(name: &str) -> (String, PathBuf) {
    let run = format!("e2e-bad-{name}-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    stop_after_epochs(&run, &ARGS, 2);
    (run, dir)
}

/// The learner's checkpoint file named by the manifest.
fn learner_file(dir: &Path) -> PathBuf {
    let m = std::fs::read_to_string(dir.join("checkpoints/manifest.json")).unwrap();
    let name = m
        .split("\"learner\": \"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap();
    dir.join("checkpoints").join(name)
}

/// The resume is refused with exit 2 and a last line that contains every one of `words`.
fn refused(run: &str, words: &[&str]) {
    let out = relaunch(run, &["--resume"]);
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    let last = out.stderr.trim_end().lines().last().unwrap_or("");
    for w in words {
        assert!(
            last.contains(w),
            "{w:?} not in the refusal {last:?}\n{}",
            out.stderr
        );
    }
    assert_nothing_left(run);
}

#[test]
fn a_corrupted_or_truncated_learner_checkpoint_refuses_the_resume_naming_the_file() {
    let (run, dir) = stopped_run("corrupt");
    let file = learner_file(&dir);
    let good = std::fs::read(&file).unwrap();
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 0x40;
    std::fs::write(&file, &bad).unwrap();
    let name = file.file_name().unwrap().to_string_lossy().into_owned();
    refused(&run, &[&name, "corrupted checkpoint", "checksum"]);
    std::fs::write(&file, &good[..good.len() / 3]).unwrap();
    refused(&run, &[&name, "corrupted checkpoint", "truncated"]);
    // Put back, the run resumes and finishes as if nothing had happened.
    std::fs::write(&file, &good).unwrap();
    let out = relaunch(&run, &["--resume"]);
    assert!(out.status.success(), "{}", out.stderr);
    assert_eq!(&metrics_without_timing(&dir), reference());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_inconsistent_checkpoint_refuses_the_resume_naming_both_files() {
    let (run, dir) = stopped_run("inconsistent");
    let manifest = dir.join("checkpoints/manifest.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    // The learner killed between two files of an older layout, simulated: the manifest one
    // epoch behind its learner file.
    let behind = text.replace("\"epoch\": 2", "\"epoch\": 1");
    assert_ne!(behind, text);
    std::fs::write(&manifest, behind).unwrap();
    refused(
        &run,
        &["manifest.json", "learner-", "inconsistent checkpoint"],
    );
    std::fs::write(&manifest, &text).unwrap();
    // The reward-trainer's journal of the checkpoint's epoch holds the cycles it replays on
    // top of its last state file. A checkpoint taken mid-epoch (the stop landed between two
    // cycles) needs it: without it, no resume. One taken at the epoch's end does not read it
    // (its cycles come after the checkpoint and are cut): the resume below then runs without
    // it and must still end with the reference's metrics.
    let cycle: u64 = text
        .split("\"cycle\": ")
        .nth(1)
        .and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .expect("the manifest has a cycle");
    let journal = dir.join("checkpoints").join(format!(
        "reward-journal-{}.bin",
        cycle / SMOKE_CYCLES_PER_EPOCH
    ));
    let keep = std::fs::read(&journal).ok();
    let _ = std::fs::remove_file(&journal);
    if !cycle.is_multiple_of(SMOKE_CYCLES_PER_EPOCH) {
        refused(
            &run,
            &["reward-journal-", "not in the reward-trainer's journal"],
        );
        std::fs::write(
            &journal,
            keep.expect("a mid-epoch checkpoint has its journal"),
        )
        .unwrap();
    }
    let out = relaunch(&run, &["--resume"]);
    assert!(out.status.success(), "{}", out.stderr);
    assert_eq!(&metrics_without_timing(&dir), reference());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_nan_in_the_config_is_refused_before_anything_starts() {
    let cfg = std::env::temp_dir().join(format!("imagine-nan-{}.toml", std::process::id()));
    std::fs::write(&cfg, "[policy]\nnoise_eps = nan\n").unwrap();
    let run = format!("e2e-bad-nan-{}", std::process::id());
    let out = launch(&run, &["--config", cfg.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", out.stderr);
    assert!(
        out.stderr
            .contains("policy.noise_eps: NaN is not a finite number"),
        "{}",
        out.stderr
    );
    assert!(
        !out.dir.join("logs/learner-0.log").exists(),
        "no role started"
    );
    let _ = std::fs::remove_file(&cfg);
    let _ = std::fs::remove_dir_all(&out.dir);
}

/// Publish malformed episodes, a malformed order and a malformed goal book into run `run` as
/// one of its launch, and well-formed episodes and a stop order as a process of another launch
/// of the run, until `dir` holds 6 epoch rows.
fn inject_garbage(run: &str, dir: &Path) -> u64 {
    let token = imagine_e2e::launch_token_of(run);
    let ipc = Ipc::open(run, dir, "injector", token).expect("join the run");
    let stale = Ipc::open(run, dir, "stale", token ^ 1).expect("join the run");
    let stale_episodes = stale.episode_publisher().unwrap();
    let stale_orders = stale.blob_publisher(BlobService::Orders).unwrap();
    let episodes = ipc.episode_publisher().unwrap();
    let orders = ipc.blob_publisher(BlobService::Orders).unwrap();
    let books = ipc.blob_publisher(BlobService::GoalBook).unwrap();
    let (learner, trainer) = (
        ipc.notifier(Wake::Learner).unwrap(),
        ipc.notifier(Wake::RewardTrainer).unwrap(),
    );
    let mut sent = 0u64;
    let start = std::time::Instant::now();
    while epochs_written(dir) < 6 && start.elapsed() < Duration::from_secs(300) {
        let k = sent % 3;
        let _ = episodes.send_with(|m: &mut EpisodeMsg| match k {
            // More descriptions than the message holds.
            0 => m.n_descriptions = 60,
            // A NaN, which would poison every network.
            1 => m.observations[7][5] = f32::NAN,
            // A description id outside the catalogue.
            _ => {
                m.n_descriptions = 2;
                m.descriptions[0] = 9999;
            }
        });
        let _ = orders.send(b"not an order at all, but long enough for a header");
        // Of another launch: a stop order and an episode of the current cycle, well formed.
        let _ = stale_orders.send(&encode(BlobKind::CycleOrder, 1 << 40, &Order::Stop));
        let _ = stale_episodes.send_with(|m: &mut EpisodeMsg| m.cycle = 0);
        let book = GoalBook {
            version: 1 << 40,
            reward_version: 0,
            goals: vec![GoalEntry {
                id: 0,
                text: "Go left".into(),
                imagined: false,
                embedding: vec![0.0; 3],
            }],
        };
        let _ = books.send(&encode(BlobKind::GoalBook, 1 << 40, &book));
        wake(&learner);
        wake(&trainer);
        sent += 1;
        std::thread::sleep(Duration::from_millis(150));
    }
    sent
}

#[test]
fn malformed_messages_are_dropped_and_change_nothing() {
    let run = format!("e2e-bad-inject-{}", std::process::id());
    let dir = repo_root().join("runs").join(&run);
    let child = launch_background(&run, &ARGS);
    wait_for("the learner's log", Duration::from_secs(60), || {
        dir.join("logs/learner-0.log").exists()
    });
    let sent = inject_garbage(&run, &dir);
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(sent > 3, "only {sent} rounds of garbage were sent");
    let log = |f: &str| std::fs::read_to_string(dir.join("logs").join(f)).unwrap_or_default();
    assert!(
        log("learner-0.log").contains("bad episode dropped"),
        "the learner saw no bad episode"
    );
    assert!(log("reward-trainer-0.log").contains("bad episode dropped"));
    assert!(log("learner-0.log").contains("bad goal-book message dropped"));
    for role in ["learner-0.log", "reward-trainer-0.log", "actor-0.log"] {
        assert!(
            log(role).contains("a message of another launch of this run"),
            "{role}: the other launch's messages were not dropped as such"
        );
    }
    assert!(log("actor-0.log").contains("bad order dropped"));
    assert_eq!(
        &metrics_without_timing(&dir),
        reference(),
        "garbage changed the run"
    );
    assert_nothing_left(&run);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A tmpfs of `mib` MiB at a fresh directory (`tag` tells apart those of one test process),
/// read-only when asked, unmounted on drop.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn new(tag: &str, mib: u32, read_only: bool) -> SmallDisk {
        let d = std::env::temp_dir().join(format!("imagine-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let ro = if read_only { ",ro" } else { "" };
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m{ro}"), "tmpfs"])
            .arg(&d)
            .status()
            .expect("mount runs");
        assert!(
            st.success(),
            "this test mounts a small tmpfs: it needs root (as CI has)"
        );
        SmallDisk(d)
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `deploy/run_local.sh --no-build ARGS`, its output when it ends, failing the test if it
/// does not within `within` (then it is stopped with SIGTERM, and SIGKILL 30 s later).
fn run_within(args: &[&str], within: Duration) -> std::process::Output {
    imagine_e2e::build_binaries();
    let child = Command::new(repo_root().join("deploy/run_local.sh"))
        .arg("--no-build")
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(within) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            let _ = Command::new("kill")
                .args(["-TERM", &pid.to_string()])
                .status();
            let out = rx.recv_timeout(Duration::from_secs(30));
            if out.is_err() {
                let _ = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status();
            }
            panic!("{args:?} did not end within {within:?}");
        }
    }
}

/// No process and no shared-memory file of run `run` in `dir` is left.
fn nothing_left_of(run: &str, dir: &Path) {
    let prefix = imagine_common::wire::Services::new(run, dir)
        .expect("a valid run")
        .shm_prefix();
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(shm.is_empty(), "shared memory left: {shm:?}");
    let procs = imagine_e2e::processes_of(run);
    assert!(procs.is_empty(), "processes left: {procs:?}");
}

/// A run stopped by a full disk: exit 2, a last line that names the path that could not be
/// written, once, and says why; no restart, no role that panicked (status 101), no torn file,
/// nothing left. `stderr` is the launcher's (launcher.log is on the full disk).
fn stopped_by_the_full_disk(out: &std::process::Output, run: &str, disk: &Path) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let last = stderr.trim_end().lines().last().unwrap_or("");
    let disk = disk.to_string_lossy();
    assert!(last.contains(&*disk), "{last}");
    match last.find(": No space left on device") {
        // The role's own words: the file it could not write, named once.
        Some(at) => {
            let path = last[..at].rsplit(' ').next().unwrap();
            assert!(path.starts_with(&*disk), "{path} in {last}");
            assert_eq!(last.matches(path).count(), 1, "{path} twice in {last}");
        }
        // Its words were lost too: the launcher names the run directory.
        None => assert!(
            last.contains("failed (disk full or read-only: free space and resume)"),
            "{last}"
        ),
    }
    assert!(
        !stderr.contains("restart"),
        "restarted after a full disk:\n{stderr}"
    );
    assert!(
        !stderr.contains("status 101"),
        "a role panicked on the full disk:\n{stderr}"
    );
    let dir = Path::new(&*disk).join(run);
    let torn: Vec<_> = std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(torn.is_empty(), "temporary files left: {torn:?}");
    // What the manifest names is whole: the resume would load it (refused only for space).
    if dir.join("checkpoints/manifest.json").exists() {
        let f = learner_file(&dir);
        let bytes = std::fs::read(&f).unwrap();
        assert!(
            imagine_common::wire::peek_version(&bytes).is_ok(),
            "{} is torn",
            f.display()
        );
    }
    // config.toml is whole too (written atomically before the start).
    let cfg = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    imagine_common::config::Config::from_toml(&cfg, "config.toml").unwrap();
    nothing_left_of(run, &dir);
}

#[test]
fn a_full_disk_stops_the_run_naming_the_path_without_a_torn_file_or_a_restart_loop() {
    // The run fills the disk itself (its checkpoints).
    let disk = SmallDisk::new("full", 10, false);
    let run = format!("e2e-bad-full-{}", std::process::id());
    let runs = disk.0.to_string_lossy().into_owned();
    let mut args = vec!["--run-id", run.as_str(), "--runs-dir", runs.as_str()];
    args.extend(ARGS);
    let out = run_within(&args, Duration::from_secs(300));
    stopped_by_the_full_disk(&out, &run, &disk.0);
}

#[test]
fn a_disk_filled_by_someone_else_mid_run_stops_it_once_even_when_no_role_can_say_why() {
    // Everything is full, the roles' stderr files too: their last words cannot be written.
    let disk = SmallDisk::new("filled", 64, false);
    let run = format!("e2e-bad-filled-{}", std::process::id());
    let dir = disk.0.join(&run);
    let runs = disk.0.to_string_lossy().into_owned();
    let mut args = vec!["--run-id", run.as_str(), "--runs-dir", runs.as_str()];
    args.extend(ARGS);
    let filler = disk.0.join("filler");
    let fill = std::thread::spawn(move || {
        wait_for("the first epoch", Duration::from_secs(120), || {
            epochs_written(&dir) >= 1
        });
        let mut f = std::fs::File::create(&filler).unwrap();
        let chunk = vec![0u8; 1 << 16];
        let mut n = 0u64;
        loop {
            use std::io::Write;
            match f.write(&chunk) {
                Ok(k) if k > 0 => n += k as u64,
                _ => break,
            }
        }
        n
    });
    let out = run_within(&args, Duration::from_secs(300));
    let filled = fill.join().unwrap();
    assert!(filled > 0, "nothing was filled");
    stopped_by_the_full_disk(&out, &run, &disk.0);
}

/// `args` are refused with exit 2 and one line that starts with `says`, before any run
/// directory (`<runs>/<run>`) is made or any role starts.
fn refused_before_anything(run: &str, runs: &Path, args: &[&str], says: &str) -> String {
    let runs_arg = runs.to_string_lossy().into_owned();
    let mut all = vec!["--runs-dir", runs_arg.as_str()];
    all.extend_from_slice(args);
    let out = run_within(&all, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    assert!(stderr.starts_with(says), "{args:?}: {stderr}");
    assert!(
        !runs.join(run).exists(),
        "{args:?} made {}",
        runs.join(run).display()
    );
    // (An id like "-x" is on too many command lines to look for; its run has no directory.)
    if imagine_common::run_dir::check_run_id(run).is_ok() {
        assert!(imagine_e2e::processes_of(run).is_empty());
    }
    stderr
}

#[test]
fn bad_ids_and_seeds_and_a_run_too_big_for_the_memory_are_one_line_before_anything_is_made() {
    let runs = std::env::temp_dir().join(format!("imagine-early-{}", std::process::id()));
    let run = format!("e2e-bad-early-{}", std::process::id());
    for (id, args, says) in [
        (
            "-x",
            vec!["--run-id=-x"],
            "imagine-launch: invalid value '-x' for '--run-id <ID>': \"-x\": must not start",
        ),
        (
            "--help",
            vec!["--run-id=--help"],
            "imagine-launch: invalid value '--help' for '--run-id <ID>'",
        ),
        ("-x", vec!["--run-id", "-x"], "imagine-launch: "),
    ] {
        refused_before_anything(id, &runs, &args, says);
    }
    for seed in ["18446744073709551615", "9223372036854775808"] {
        refused_before_anything(
            &run,
            &runs,
            &["--run-id", &run, "--preset", "smoke", "--seed", seed],
            &format!(
                "imagine-launch: imagine-config: run.seed: {seed} is outside \
                 0..=9223372036854775807 (TOML integers are 64-bit signed)"
            ),
        );
    }
    // The case: inside the accepted range, far beyond any machine's memory.
    let big = std::env::temp_dir().join(format!("imagine-big-{}.toml", std::process::id()));
    std::fs::write(&big, "[policy]\nbuffer_episodes = 10000000\n").unwrap();
    let line = refused_before_anything(
        &run,
        &runs,
        &["--run-id", &run, "--config", big.to_str().unwrap()],
        "imagine-launch: imagine-config: policy.buffer_episodes = 10000000 needs 930.5 GB of \
         replay (6 shards × 10000000 episodes × 15509 B",
    );
    assert!(
        line.contains(" GB available (MemAvailable in /proc/meminfo)")
            || line.contains(" available (the cgroup limit "),
        "{line}"
    );
    let _ = std::fs::remove_file(&big);
    assert!(!runs.exists(), "the runs directory was made");
}

#[test]
fn a_runs_directory_that_is_a_file_or_read_only_is_one_line_naming_it() {
    let run = format!("e2e-bad-ro-{}", std::process::id());
    let ro = SmallDisk::new("ro", 1, true);
    refused_before_anything(
        &run,
        &ro.0,
        &["--run-id", &run, "--preset", "smoke"],
        &format!(
            "imagine-launch: cannot make the run directory {}/{run}: Read-only file system",
            ro.0.display()
        ),
    );
    let file = std::env::temp_dir().join(format!("imagine-a-file-{}", std::process::id()));
    std::fs::write(&file, "x").unwrap();
    refused_before_anything(
        &run,
        &file,
        &["--run-id", &run, "--preset", "smoke"],
        &format!(
            "imagine-launch: runs directory {} is a file, not a directory",
            file.display()
        ),
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
    let _ = std::fs::remove_file(&file);
}

/// The mixed build: a learner rebuilt alone next to an actor of an older build (here a
/// stand-in answering another wire schema). Started, they would drop each other's every message
/// and the learner would replace the actors until its restart budget ran out; the launch is
/// refused before anything starts, naming each binary's schema.
#[test]
fn binaries_of_two_builds_are_refused_naming_each_before_anything_starts() {
    use std::os::unix::fs::PermissionsExt;
    imagine_e2e::build_binaries();
    let release = repo_root().join("target/release");
    let bins = std::env::temp_dir().join(format!("imagine-mixed-bin-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&bins);
    std::fs::create_dir_all(&bins).unwrap();
    for name in [
        "imagine-config",
        "imagine-learner",
        "imagine-reward-trainer",
    ] {
        std::os::unix::fs::symlink(release.join(name), bins.join(name)).unwrap();
    }
    let actor = bins.join("imagine-actor");
    let real = release.join("imagine-actor");
    std::fs::write(
        &actor,
        format!(
            "#!/bin/sh\n[ \"$1\" = --wire-schema ] && {{ echo 00000000deadbeef; exit 0; }}\n\
             exec {} \"$@\"\n",
            real.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&actor, std::fs::Permissions::from_mode(0o755)).unwrap();
    let ours = imagine_common::wire::WIRE_SCHEMA.to_string();
    let run = format!("e2e-bad-mixed-{}", std::process::id());
    let runs = std::env::temp_dir().join(format!("imagine-mixed-{}", std::process::id()));
    let bin_arg = bins.to_string_lossy().into_owned();
    let line = refused_before_anything(
        &run,
        &runs,
        &["--bin-dir", &bin_arg, "--run-id", &run, "--preset", "smoke"],
        "imagine-launch: the binaries in ",
    );
    assert!(line.contains("come from different builds"), "{line}");
    assert!(
        line.contains(&format!("imagine-learner wire schema {ours}")),
        "{line}"
    );
    assert!(
        line.contains("imagine-actor wire schema 00000000deadbeef"),
        "{line}"
    );
    assert!(!runs.exists(), "the runs directory was made");
    let _ = std::fs::remove_dir_all(&bins);
}
