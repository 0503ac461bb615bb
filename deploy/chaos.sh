#!/usr/bin/env bash
# Chaos run: lock-step runs whose processes are killed at random times, each compared with an
# uninterrupted run of the same config.
#
#   deploy/chaos.sh [--runs M] [--kills K] [--seed S] [--preset NAME] [--epochs E]
#                   [--actors N] [--runs-dir DIR] [--keep] [--no-build]
#
# Defaults: 10 runs, 4 kills per run, seed 1, the `smoke` preset, 6 epochs, 2 actors, runs in a
# fresh temporary directory (removed at the end unless --keep). The seed fixes the whole plan
# (which process, which signal, when), printed before each run; the timing of the processes
# themselves is not seeded, so the same plan lands at slightly different points of the run.
# Each kill picks a live process of a random kind (an actor, the learner, the reward-trainer)
# and sends it SIGKILL or SIGTERM (from outside the launcher, a SIGTERM is a crash to restart).
# A run passes when it finishes with exit 0 and metrics/{epochs,reward,reward_goals}.csv equal
# the reference's, timing and memory columns aside (headers seconds*, *_seconds, *per_s,
# *_mib). The last line is "K kills in M runs: n/M identical"; the exit status is 0 only when
# n = M.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

runs=10 kills=4 seed=1 preset=smoke epochs=6 actors=2 runs_dir="" keep=0 build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) runs=${2:?--runs needs a number}; shift 2 ;;
    --kills) kills=${2:?--kills needs a number}; shift 2 ;;
    --seed) seed=${2:?--seed needs a number}; shift 2 ;;
    --preset) preset=${2:?--preset needs a name}; shift 2 ;;
    --epochs) epochs=${2:?--epochs needs a number}; shift 2 ;;
    --actors) actors=${2:?--actors needs a number}; shift 2 ;;
    --runs-dir) runs_dir=${2:?--runs-dir needs a directory}; shift 2 ;;
    --keep) keep=1; shift ;;
    --no-build) build=0; shift ;;
    -h|--help) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "chaos.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
for v in runs kills seed epochs actors; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "chaos.sh: --$v must be a whole number, not '${!v}'" >&2; exit 2; }
done
[ "$runs" -ge 1 ] || { echo "chaos.sh: --runs must be at least 1" >&2; exit 2; }

if [ "$build" = 1 ]; then
  echo "building (release)…" >&2
  (cd "$root" && cargo build --release --workspace --bins -q) || { echo "chaos.sh: build failed" >&2; exit 2; }
fi
if [ -z "$runs_dir" ]; then
  runs_dir=$(mktemp -d -t imagine-chaos.XXXXXX)
  [ "$keep" = 1 ] || trap 'rm -rf "$runs_dir"' EXIT
fi
mkdir -p "$runs_dir"
runs_dir=$(cd "$runs_dir" && pwd)
tag="chaos-s$seed-$$"
common=(--no-build --preset "$preset" --epochs "$epochs" --actors "$actors" --runs-dir "$runs_dir"
  --max-restarts $((kills + 2)))

# The metrics of run directory $1 without the columns that differ between identical runs.
stable_metrics() {
  local f
  for f in epochs reward reward_goals; do
    echo "== $f.csv"
    [ -f "$1/metrics/$f.csv" ] || { echo "(missing)"; continue; }
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) keep[i] = ($i !~ /^seconds|_seconds$|per_s$|_mib$/) }
             { line = ""; for (i = 1; i <= NF; i++) if (keep[i]) line = line $i ","; print line }' \
      "$1/metrics/$f.csv"
  done
}

# The pid of a live process of kind $2 (actor, learner, reward-trainer) of run directory $1.
pid_of_kind() {
  local p cmd
  for p in /proc/[0-9]*; do
    cmd=$(tr '\0' ' ' 2>/dev/null <"$p/cmdline") || continue
    case "$cmd" in
      *"imagine-$2 "*"--run-dir $1"*) echo "${p#/proc/}"; return 0 ;;
    esac
  done
  return 1
}

echo "reference: an uninterrupted run ($preset, $epochs epochs, $actors actors)"
start=$SECONDS
"$root/deploy/run_local.sh" "${common[@]}" --run-id "$tag-ref" >/dev/null 2>"$runs_dir/$tag-ref.stderr" || {
  echo "chaos.sh: the reference run failed: $(tail -n 1 "$runs_dir/$tag-ref.stderr")" >&2
  exit 1
}
ref_seconds=$((SECONDS - start))
stable_metrics "$runs_dir/$tag-ref" >"$runs_dir/$tag-ref.metrics"
echo "reference done in ${ref_seconds} s"
# Kills fall in the first 80 % of an uninterrupted run's time, in tenths of a second.
window=$(( ref_seconds * 8 > 10 ? ref_seconds * 8 : 10 ))

RANDOM=$seed
kinds=(actor learner reward-trainer)
signals=(KILL TERM)
identical=0 sent=0
for ((r = 1; r <= runs; r++)); do
  id="$tag-$r"
  dir="$runs_dir/$id"
  # The plan: K (delay in tenths of a second after the previous kill, kind, signal).
  plan=()
  for ((k = 0; k < kills; k++)); do
    plan+=("$((RANDOM % (window / kills + 1) + 2)) ${kinds[RANDOM % 3]} ${signals[RANDOM % 2]}")
  done
  "$root/deploy/run_local.sh" "${common[@]}" --run-id "$id" >/dev/null 2>"$dir.stderr" &
  launcher=$!
  done_kills=()
  for step in "${plan[@]}"; do
    read -r tenths kind sig <<<"$step"
    sleep "$((tenths / 10)).$((tenths % 10))"
    kill -0 "$launcher" 2>/dev/null || break
    # A process of that kind may be restarting: look for it for up to 5 s.
    pid=""
    for _ in $(seq 50); do
      pid=$(pid_of_kind "$dir" "$kind") && break
      kill -0 "$launcher" 2>/dev/null || break
      sleep 0.1
    done
    if [ -n "$pid" ] && kill -"$sig" "$pid" 2>/dev/null; then
      done_kills+=("$kind/$sig")
      sent=$((sent + 1))
    fi
  done
  # Every wait has a deadline: 20 reference runs' time plus the restarts' back-off.
  deadline=$((SECONDS + 20 * ref_seconds + 120))
  while kill -0 "$launcher" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.2; done
  if kill -0 "$launcher" 2>/dev/null; then
    kill -TERM "$launcher"; wait "$launcher" || true
    verdict="HUNG (stopped after $((20 * ref_seconds + 120)) s)"
  elif wait "$launcher"; then
    stable_metrics "$dir" >"$dir.metrics"
    if cmp -s "$dir.metrics" "$runs_dir/$tag-ref.metrics"; then
      verdict=identical; identical=$((identical + 1))
    else
      verdict="DIFFERENT (diff $dir.metrics $runs_dir/$tag-ref.metrics)"
    fi
  else
    verdict="FAILED (exit $?): $(tail -n 1 "$dir.stderr")"
  fi
  restarts=$(grep -c "restart [0-9]*/" "$dir/logs/launcher.log" 2>/dev/null || true)
  echo "run $r/$runs: kills ${done_kills[*]:-none}; $restarts restarts; $verdict"
done
echo "$sent kills in $runs runs: $identical/$runs identical"
[ "$identical" = "$runs" ]
