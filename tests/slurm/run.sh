#!/usr/bin/env bash
# A real single-node Slurm (munged, slurmctld, slurmd from Debian's slurm-wlm and munge) runs
# deploy/sweep's job arrays:
#   (a) deploy/sweeps/ci-smoke.toml (2 conditions × 2 seeds of the smoke preset): 4 runs done,
#       complete metrics, `deploy/sweep status` all done, one report with both groups;
#   (b) a longer run requeued mid-run (`scontrol requeue`, after its first checkpoint): it
#       resumes from its checkpoint and ends with the metrics of an uninterrupted run of the
#       same seed (timing and memory columns aside);
#   (c) a run longer than its 1-minute time limit: Slurm's warning SIGTERM (--signal=B:TERM@30)
#       reaches the launcher through the batch shell, the run stops resumable (not done), and
#       `deploy/sweep submit` again continues it until it is done.
# Called by .ci/run after the cargo tests. Fails (never skips) when Slurm is missing. Runs
# itself in a new PID namespace, so finished job steps are reaped and nothing outlives it.
#   tests/slurm/run.sh            KEEP=1 keeps the temporary directory
set -euo pipefail

if [ "${IMAGINE_SLURM_TEST_NS:-}" != 1 ]; then
  command -v unshare >/dev/null || { echo "tests/slurm/run.sh: FAIL: unshare (util-linux) is missing" >&2; exit 1; }
  exec env IMAGINE_SLURM_TEST_NS=1 unshare --fork --pid --mount-proc "$0" "$@"
fi

start=$(date +%s)
repo=$(cd "$(dirname "$0")/../.." && pwd)
cd "$repo"
fail() { echo "tests/slurm/run.sh: FAIL: $*" >&2; exit 1; }
say() { echo "tests/slurm/run.sh: $*" >&2; }

for b in munged slurmctld slurmd sbatch squeue scontrol sinfo; do
  command -v "$b" >/dev/null ||
    fail "$b not found: Slurm is not installed (apt-get install -y slurm-wlm munge; .ci/run does this)"
done

T=$(mktemp -d /tmp/imagine-slurm.XXXXXX)
daemons=()
stop_daemons() {
  local p i
  # Reverse order: slurmd, slurmctld, then munged (the others authenticate through it).
  for ((i = ${#daemons[@]} - 1; i >= 0; i--)); do
    p=${daemons[$i]}
    kill -TERM "$p" 2>/dev/null || continue
    for _ in $(seq 1 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
    wait "$p" 2>/dev/null || true
  done
  daemons=()
}
finish() {
  local rc=$?
  stop_daemons
  if [ "$rc" != 0 ]; then
    for f in "$T"/slurmctld.log "$T"/slurmd.log "$T"/munged.out; do
      [ -f "$f" ] && { echo "--- last lines of $f" >&2; tail -n 20 "$f" >&2; }
    done
    for f in "$T"/runs/*/slurm/logs/*.out; do
      [ -f "$f" ] && { echo "--- $f" >&2; tail -n 20 "$f" >&2; }
    done
  fi
  if [ "${KEEP:-0}" = 1 ] || [ "$rc" != 0 ]; then
    echo "tests/slurm/run.sh: files kept in $T" >&2
  else
    rm -rf "$T"
  fi
  echo "tests/slurm/run.sh: $([ "$rc" = 0 ] && echo PASS || echo FAIL) in $(($(date +%s) - start)) s wall time" >&2
  exit "$rc"
}
trap finish EXIT
trap 'exit 130' INT TERM

# Poll COMMAND until it succeeds or SECONDS pass: `until_ok SECONDS WHAT COMMAND…`.
until_ok() {
  local limit=$1 what=$2 t0
  shift 2
  t0=$(date +%s)
  until "$@" >/dev/null 2>&1; do
    [ $(($(date +%s) - t0)) -lt "$limit" ] || fail "timed out after ${limit}s waiting for $what"
    sleep 0.2
  done
}

# ---- the cluster --------------------------------------------------------------------------
say "building the workspace binaries"
timeout 3600 cargo build --release --workspace --bins -q || fail "cargo build failed"

H=$(hostname -s)
mkdir -p "$T/munge" "$T/state" "$T/spool"
chmod 700 "$T/munge"
dd if=/dev/urandom of="$T/munge/munge.key" bs=1 count=1024 status=none
chmod 400 "$T/munge/munge.key"
munged --foreground --force -S "$T/munge/munge.sock" --key-file="$T/munge/munge.key" \
  --pid-file="$T/munge/munged.pid" --log-file="$T/munge/munged.log" \
  --seed-file="$T/munge/munged.seed" >>"$T/munged.out" 2>&1 &
daemons+=($!)
until_ok 30 "munged" timeout 10 sh -c "munge -n -S '$T/munge/munge.sock' | unmunge -S '$T/munge/munge.sock'"

cat >"$T/slurm.conf" <<EOF
ClusterName=imagine
SlurmctldHost=$H
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$T/munge/munge.sock
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
NodeName=$H CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$T/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" >>"$T/slurmctld.out" 2>&1 &
daemons+=($!)
until_ok 60 "slurmctld" timeout 10 scontrol ping
slurmd -D -f "$SLURM_CONF" >>"$T/slurmd.out" 2>&1 &
daemons+=($!)
node_idle() { timeout 10 sinfo -h -n "$H" -o %T | grep -qx idle; }
until_ok 60 "node $H to be idle" node_idle
say "slurm up: $(timeout 10 sinfo -h -o '%P %D %T %c')"

# Job $1 has no task left in the queue. A failing squeue is not "gone", except for a job
# Slurm has already forgotten.
job_gone() {
  local out
  out=$(timeout 20 squeue -h -j "$1" -o %i 2>&1) && [ -z "$out" ] && return 0
  case "$out" in *"Invalid job id"*) return 0 ;; esac
  return 1
}
# epochs.csv rows of run directory $1 (header excluded).
rows() { if [ -f "$1/metrics/epochs.csv" ]; then echo $(($(wc -l <"$1/metrics/epochs.csv") - 1)); else echo 0; fi; }
epochs_of() { sed -n 's/^epochs = //p' "$1/config.toml" | head -1; }
# epochs.csv without timing and memory columns (they differ between identical runs).
no_timing() {
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) keep[i] = !($i ~ /^seconds/ || $i ~ /per_s$/ || $i ~ /_seconds$/ || $i ~ /_mib$/) }
           { s = ""; for (i = 1; i <= NF; i++) if (keep[i]) s = s (s == "" ? "" : ",") $i; print s }' "$1/metrics/epochs.csv"
}
job_of() { tail -n 1 "$1/slurm/jobs.txt" | cut -f1; }
runs=$T/runs

# ---- (a) the CI smoke sweep -----------------------------------------------------------------
say "(a) submitting deploy/sweeps/ci-smoke.toml"
timeout 120 deploy/sweep submit deploy/sweeps/ci-smoke.toml --runs-dir "$runs" --no-build ||
  fail "deploy/sweep submit failed"
job=$(job_of "$runs/ci-smoke")
[ -n "$job" ] || fail "no job id recorded in $runs/ci-smoke/slurm/jobs.txt"
grep -q -- '--array=0-3$' "$runs/ci-smoke/slurm/sweep.sbatch" || fail "the job array is not 0-3"
# A second submission while the first one's tasks are queued would run each run twice.
if out=$(timeout 60 deploy/sweep submit deploy/sweeps/ci-smoke.toml --runs-dir "$runs" --no-build 2>&1); then
  fail "a second submit while job $job is queued was accepted"
fi
echo "$out" | grep -q "still has .* tasks in the queue (job $job)" || fail "the second submit's refusal: $out"
until_ok 600 "job $job (ci-smoke) to leave the queue" job_gone "$job"
n=0
for id in ci-smoke-imagination-s0 ci-smoke-no-imagination-s0 ci-smoke-imagination-s1 ci-smoke-no-imagination-s1; do
  d="$runs/$id"
  [ -f "$d/config.toml" ] || fail "$id: no config.toml"
  e=$(epochs_of "$d")
  r=$(rows "$d")
  [ "$r" = "$e" ] || fail "$id: $r epoch rows, configured $e"
  grep -q "exited code=0" "$runs/ci-smoke/state/$id" || fail "$id: launcher did not exit 0: $(cat "$runs/ci-smoke/state/$id")"
  n=$((n + 1))
done
[ "$n" = 4 ] || fail "expected 4 runs, checked $n"
grep -q '^onset = "never"' "$runs/ci-smoke-no-imagination-s0/config.toml" || fail "the override did not reach the run's config"
status=$(timeout 60 deploy/sweep status deploy/sweeps/ci-smoke.toml --runs-dir "$runs") || fail "deploy/sweep status failed"
echo "$status"
[ "$(echo "$status" | awk '$2 == "done"' | wc -l)" = 4 ] || fail "status does not show 4 done runs"
echo "$status" | grep -q "^4 runs: 4 done" || fail "status summary is not '4 runs: 4 done'"
timeout 120 deploy/sweep report deploy/sweeps/ci-smoke.toml --runs-dir "$runs" || fail "deploy/sweep report failed"
rep="$runs/ci-smoke/report/report.md"
[ -f "$rep" ] || fail "no report at $rep"
grep -q '^- \*\*imagination\*\*: 2 run(s)' "$rep" && grep -q '^- \*\*no-imagination\*\*: 2 run(s)' "$rep" ||
  fail "the report does not have both groups of 2 runs ($rep)"
grep -q "^## Welch's t-tests" "$rep" && grep -q '^| final SR_test | imagination | no-imagination |' "$rep" ||
  fail "the report has no Welch's t-test between the two groups ($rep)"
say "(a) passed: 4 runs done, status and report checked"

# ---- (b) a task requeued mid-run resumes from its checkpoint --------------------------------
cat >"$T/ci-requeue.toml" <<'EOF'
name = "ci-requeue"
seeds = [0]
[resources]
cores = 1
time_limit = "00:15:00"
[slurm]
grace_seconds = 30
[[condition]]
name = "requeued"
preset = "smoke"
overrides.run.epochs = 16
[[condition]]
name = "reference"
preset = "smoke"
overrides.run.epochs = 16
EOF
say "(b) submitting a 16-epoch run and its uninterrupted reference"
timeout 120 deploy/sweep submit "$T/ci-requeue.toml" --runs-dir "$runs" --no-build || fail "submit (b) failed"
job=$(job_of "$runs/ci-requeue")
run=$runs/ci-requeue-requeued-s0
ref=$runs/ci-requeue-reference-s0
task=$(awk -F'\t' '$2 == "ci-requeue-requeued-s0" { print $1 }' "$runs/ci-requeue/slurm/tasks.tsv")
[ -n "$task" ] || fail "no task for ci-requeue-requeued-s0 in tasks.tsv"
first_checkpoint() { [ -f "$run/checkpoints/learner.epoch" ] || [ -f "$run/checkpoints/manifest.json" ]; }
until_ok 300 "the first checkpoint of $run" first_checkpoint
at=$(rows "$run")
total=$(epochs_of "$run")
status=$(timeout 60 deploy/sweep status "$T/ci-requeue.toml" --runs-dir "$runs") || fail "status (b) failed"
echo "$status" | grep -E "^ci-requeue-requeued-s0 +running .* RUNNING" >/dev/null ||
  fail "status does not show the run running with its squeue state RUNNING:
$status"
[ "$at" -lt "$total" ] || fail "the run finished ($at of $total epochs) before it could be requeued: make it longer"
timeout 30 scontrol requeue "${job}_${task}" || fail "scontrol requeue ${job}_${task} failed"
say "(b) requeued task ${job}_${task} after $at of $total epochs"
# Slurm holds a requeued job for about two minutes (its begin time); release it now so the
# test does not wait for that.
task_pending() { timeout 20 squeue -h -j "${job}_${task}" -o %T | grep -qx PENDING; }
until_ok 60 "the requeued task to be pending" task_pending
status=$(timeout 60 deploy/sweep status "$T/ci-requeue.toml" --runs-dir "$runs") || fail "status (b) failed"
echo "$status" | grep -E "^ci-requeue-requeued-s0 +queued .* PENDING +slurm PENDING; resumes from its checkpoint" >/dev/null ||
  fail "status does not show the requeued run queued (PENDING):
$status"
timeout 30 scontrol update JobId="${job}_${task}" StartTime=now || fail "could not move the requeued task's start time"
until_ok 900 "job $job (ci-requeue) to leave the queue" job_gone "$job"
log="$runs/ci-requeue/slurm/logs/${job}_${task}.out"
[ "$(grep -c ': run ci-requeue-requeued-s0 ' "$log")" -ge 2 ] || fail "task ${job}_${task} did not start twice (see $log)"
grep ': run ci-requeue-requeued-s0 ' "$log" | tail -n 1 | grep -q -- '--resume' || fail "the requeued task did not pass --resume"
resumed=$(grep "resumed from checkpoint" "$run/logs/learner-0.log") ||
  fail "the requeued run's learner log does not say 'resumed from checkpoint' (see $run/logs/)"
say "(b) learner: ${resumed#*Z }"
[ "$(rows "$run")" = 16 ] || fail "the requeued run has $(rows "$run") epoch rows, expected 16"
[ "$(rows "$ref")" = 16 ] || fail "the reference run has $(rows "$ref") epoch rows, expected 16"
if ! diff <(no_timing "$ref") <(no_timing "$run") >"$T/metrics.diff"; then
  head -n 20 "$T/metrics.diff" >&2
  fail "the requeued run's metrics differ from the uninterrupted run's (diff above: < reference, > requeued)"
fi
status=$(timeout 60 deploy/sweep status "$T/ci-requeue.toml" --runs-dir "$runs") || fail "status (b) failed"
echo "$status"
echo "$status" | grep -q "^2 runs: 2 done" || fail "status (b) does not show 2 done runs"
say "(b) passed: requeued after $at epochs, resumed from its checkpoint, same metrics as the reference"

# ---- (c) a time limit: the warning SIGTERM is forwarded and submit again continues -------
cat >"$T/ci-timelimit.toml" <<'EOF'
name = "ci-timelimit"
seeds = [0]
[resources]
cores = 1
time_limit = "1"
[slurm]
grace_seconds = 30
[[condition]]
name = "long"
preset = "smoke"
overrides.run.epochs = 100
EOF
run=$runs/ci-timelimit-long-s0
say "(c) submitting a 100-epoch run with a 1-minute time limit (SIGTERM 30 s before it)"
timeout 120 deploy/sweep submit "$T/ci-timelimit.toml" --runs-dir "$runs" --no-build || fail "submit (c) failed"
job=$(job_of "$runs/ci-timelimit")
until_ok 240 "job $job (ci-timelimit) to leave the queue" job_gone "$job"
log="$runs/ci-timelimit/slurm/logs/${job}_0.out"
grep -q "SIGTERM: stopping the launcher" "$log" || fail "the batch shell got no SIGTERM before the time limit (see $log)"
first=$(rows "$run")
[ "$first" -lt 100 ] || fail "the run finished ($first of 100 epochs) within its time limit: make it longer"
code=$(sed -n 's/^exited code=\([0-9]*\).*/\1/p' "$runs/ci-timelimit/state/ci-timelimit-long-s0")
case "$code" in 3 | 130 | 143) ;; *) fail "after the time limit's SIGTERM the launcher exited '${code}' (expected 3, or 130/143 from a signal)" ;; esac
status=$(timeout 60 deploy/sweep status "$T/ci-timelimit.toml" --runs-dir "$runs") || fail "status (c) failed"
echo "$status"
echo "$status" | grep -E "^ci-timelimit-long-s0 +stopped " >/dev/null || fail "a run stopped by its time limit is not shown as stopped"
say "(c) stopped by the time limit after $first of 100 epochs (launcher exit $code); submitting again until done"
for round in 2 3 4 5 6 7 8 9 10; do
  timeout 120 deploy/sweep submit "$T/ci-timelimit.toml" --runs-dir "$runs" --no-build || fail "submit (c) round $round failed"
  job=$(job_of "$runs/ci-timelimit")
  until_ok 240 "job $job (ci-timelimit, round $round) to leave the queue" job_gone "$job"
  grep ': run ci-timelimit-long-s0 ' "$runs/ci-timelimit/slurm/logs/${job}_0.out" | tail -n 1 | grep -q -- '--resume' ||
    fail "round $round did not pass --resume"
  say "(c) round $round: $(rows "$run") of 100 epochs"
  [ "$(rows "$run")" = 100 ] && break
done
[ "$(rows "$run")" = 100 ] || fail "the run is not done after $round submissions ($(rows "$run") of 100 epochs)"
grep -q "resumed from checkpoint" "$run/logs/learner-0.log" || fail "(c): no 'resumed from checkpoint' in the learner log"
timeout 60 deploy/sweep status "$T/ci-timelimit.toml" --runs-dir "$runs" | grep -q "^1 runs: 1 done" || fail "status (c) is not done"
out=$(timeout 60 deploy/sweep submit "$T/ci-timelimit.toml" --runs-dir "$runs" --no-build 2>&1) || fail "submit of a done sweep failed: $out"
echo "$out" | grep -q "nothing to submit" || fail "a done sweep was submitted again: $out"
say "(c) passed: stopped at the time limit, continued in $round submissions"
