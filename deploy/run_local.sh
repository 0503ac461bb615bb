#!/usr/bin/env bash
# Launch an IMAGINE run on this machine: N actor processes, the learner and the reward-trainer,
# talking over iceoryx2 shared memory.
#
#   deploy/run_local.sh [--preset NAME | --config FILE] [--actors N] [--epochs E] [--seed S]
#                       [--run-id ID] [--runs-dir DIR] [--resume] [--free-running] [--no-build]
#                       [--max-restarts K]
#
# Default: the `smoke` preset (a couple of minutes). The paper's run is `--preset paper`.
# Writes runs/<id>/{config.toml,logs/<role>-<k>.log,metrics/,checkpoints/,status.txt}.
# Ctrl-C or SIGTERM stops every process and removes the run's shared-memory files.
# A dead actor is restarted (at most --max-restarts times per actor). Exit status: 0 when the
# learner finished its epochs, non-zero otherwise.
set -uo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

preset=smoke
config=""
actors=""
epochs=""
seed=""
run_id=""
runs_dir=""
free=""
build=1
max_restarts=3

die() { echo "run_local.sh: $*" >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) preset="${2:?--preset needs a name}"; config=""; shift 2 ;;
    --config) config="${2:?--config needs a file}"; preset=""; shift 2 ;;
    --actors) actors="${2:?}"; shift 2 ;;
    --epochs) epochs="${2:?}"; shift 2 ;;
    --seed) seed="${2:?}"; shift 2 ;;
    --run-id) run_id="${2:?}"; shift 2 ;;
    --runs-dir) runs_dir="${2:?--runs-dir needs a directory}"; shift 2 ;;
    # Continue the run in an existing run directory from its checkpoint.
    --resume) shift ;;
    --free-running) free="--free-running"; shift ;;
    --no-build) build=0; shift ;;
    --max-restarts) max_restarts="${2:?}"; shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
if [ -n "$preset" ]; then
  config="deploy/presets/$preset.toml"
  [ -f "$config" ] || die "no preset '$preset' (have: $(ls deploy/presets | sed 's/\.toml$//' | tr '\n' ' '))"
fi
[ -f "$config" ] || die "config file $config not found"
[ -n "$run_id" ] || run_id="${preset:-custom}-$(date +%Y%m%d-%H%M%S)"
case "$run_id" in *[!A-Za-z0-9_-]*) die "--run-id: use letters, digits, '-' or '_'" ;; esac

if [ "$build" = 1 ]; then
  echo "building (release)…" >&2
  cargo build --release --workspace --bins -q || die "build failed"
fi
bin="$root/target/release"
run_dir="${runs_dir:-$root/runs}/$run_id"
mkdir -p "$run_dir/logs" "$run_dir/metrics" "$run_dir/checkpoints"

args=(--file "$config" --out "$run_dir/config.toml")
[ -n "$actors" ] && args+=(--actors "$actors")
[ -n "$epochs" ] && args+=(--epochs "$epochs")
[ -n "$seed" ] && args+=(--seed "$seed")
[ -n "$free" ] && args+=("$free")
"$bin/imagine-config" "${args[@]}" || exit 2
n_actors=$(sed -n 's/^actors = //p' "$run_dir/config.toml" | head -1)
total_epochs=$(sed -n 's/^epochs = //p' "$run_dir/config.toml" | head -1)

# Stale shared memory of a crashed run with the same id must not block a restart.
read -r shm_prefix ipc_root < <("$bin/imagine-config" --ipc-paths "$run_id") || exit 2
clean_ipc() {
  rm -f /dev/shm/"${shm_prefix}"* 2>/dev/null
  rm -rf "$ipc_root"
}
clean_ipc

common=(--run-id "$run_id" --run-dir "$run_dir" --config "$run_dir/config.toml")
declare -A pids restarts
start_actor() {
  "$bin/imagine-actor" "${common[@]}" --actor "$1" 2>>"$run_dir/logs/actor-$1.stderr" &
  pids[actor$1]=$!
}
trainer_log="$run_dir/logs/reward-trainer-0.log"
# Start the reward-trainer and wait until it is subscribed and has published (its "started"
# line): a learner that started earlier could issue a cycle whose episodes it never sees.
start_trainer() {
  local before now
  before=$(grep -c "reward-trainer started" "$trainer_log" 2>/dev/null)
  "$bin/imagine-reward-trainer" serve "${common[@]}" 2>>"$run_dir/logs/reward-trainer-0.stderr" &
  pids[trainer]=$!
  for _ in $(seq 1 600); do
    now=$(grep -c "reward-trainer started" "$trainer_log" 2>/dev/null)
    [ "${now:-0}" -gt "${before:-0}" ] && return 0
    kill -0 "${pids[trainer]}" 2>/dev/null || return 1
    sleep 0.1
  done
  return 1
}
start_learner() {
  "$bin/imagine-learner" "${common[@]}" 2>>"$run_dir/logs/learner-0.stderr" &
  pids[learner]=$!
}
stop_pid() {
  kill -TERM "$1" 2>/dev/null
  for _ in $(seq 1 50); do kill -0 "$1" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$1" 2>/dev/null
  wait "$1" 2>/dev/null
}
# The learner and the reward-trainer restart together, each from its checkpoint of the same
# epoch, so a lock-step run continues exactly as if nothing had happened.
restart_learner_and_trainer() {
  stop_pid "${pids[learner]}"
  stop_pid "${pids[trainer]}"
  start_trainer || return 1
  start_learner
}
learner_restarts=0
start_trainer || die "the reward-trainer did not start (see runs/$run_id/logs/reward-trainer-0.*)"
start_learner
for ((k = 0; k < n_actors; k++)); do restarts[$k]=0; start_actor "$k"; done
echo "run $run_id: $n_actors actors + learner + reward-trainer; logs in runs/$run_id/logs" >&2

stopping=0
cleanup() {
  stopping=1
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
  for _ in $(seq 1 50); do
    alive=0
    for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ $alive = 0 ] && break
    sleep 0.1
  done
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null; done
  wait 2>/dev/null
  clean_ipc
}
on_signal() { echo >&2; echo "run_local.sh: stopping run $run_id" >&2; cleanup; exit 130; }
trap on_signal INT TERM

start=$(date +%s)
learner_rc=""
while :; do
  # wait -n returns when any child exits (or after a signal); poll the status once a second.
  sleep 1
  if ! kill -0 "${pids[learner]}" 2>/dev/null; then
    wait "${pids[learner]}"; learner_rc=$?
    # A learner that finished exits 0; one that died resumes from its last checkpoint.
    if [ "$learner_rc" != 0 ] && [ "$learner_restarts" -lt "$max_restarts" ]; then
      learner_restarts=$((learner_restarts + 1))
      echo "$(date -Is) learner exited (status $learner_rc); restart $learner_restarts/$max_restarts of the learner and the reward-trainer from their checkpoints" \
        | tee -a "$run_dir/logs/launcher.log" >&2
      restart_learner_and_trainer && continue
      echo "run_local.sh: the reward-trainer did not restart (see runs/$run_id/logs/reward-trainer-0.*)" >&2
    fi
    break
  fi
  if ! kill -0 "${pids[trainer]}" 2>/dev/null; then
    wait "${pids[trainer]}" 2>/dev/null; rc=$?
    if [ "$learner_restarts" -lt "$max_restarts" ]; then
      learner_restarts=$((learner_restarts + 1))
      echo "$(date -Is) reward-trainer exited (status $rc); restart $learner_restarts/$max_restarts of the learner and the reward-trainer from their checkpoints" \
        | tee -a "$run_dir/logs/launcher.log" >&2
      restart_learner_and_trainer && continue
    fi
    echo "run_local.sh: the reward-trainer died (see runs/$run_id/logs/reward-trainer-0.*)" >&2
    learner_rc=1
    break
  fi
  for ((k = 0; k < n_actors; k++)); do
    if ! kill -0 "${pids[actor$k]}" 2>/dev/null; then
      wait "${pids[actor$k]}" 2>/dev/null; rc=$?
      if [ "${restarts[$k]}" -lt "$max_restarts" ]; then
        restarts[$k]=$((restarts[$k] + 1))
        echo "$(date -Is) actor $k exited (status $rc); restart ${restarts[$k]}/$max_restarts" \
          | tee -a "$run_dir/logs/launcher.log" >&2
        start_actor "$k"
      else
        echo "run_local.sh: actor $k died $((max_restarts + 1)) times; giving up" | tee -a "$run_dir/logs/launcher.log" >&2
        learner_rc=1
        break 2
      fi
    fi
  done
  if [ -t 2 ] && [ -f "$run_dir/status.txt" ]; then
    now=$(date +%s)
    line=$(cat "$run_dir/status.txt")
    done_epochs=$(echo "$line" | awk '{print $2}')
    eta=""
    if [ -n "$done_epochs" ] && [ "$done_epochs" -gt 0 ]; then
      eta=" eta $(( (now - start) * (total_epochs - done_epochs) / done_epochs ))s"
    fi
    printf '\r%s/%s%s   ' "$line" "$total_epochs" "$eta" >&2
  fi
done
[ -t 2 ] && echo >&2
cleanup
if [ "$learner_rc" = 0 ]; then
  echo "run $run_id finished: metrics in runs/$run_id/metrics/epochs.csv" >&2
else
  echo "run $run_id failed (learner status $learner_rc); see runs/$run_id/logs/" >&2
fi
exit "${learner_rc:-1}"
