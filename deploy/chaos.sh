#!/usr/bin/env bash
# Chaos run: lock-step runs whose processes are killed, frozen and stopped at random times, each
# compared with an uninterrupted run of the same config.
#
#   deploy/chaos.sh [--runs M] [--kills K] [--seed S] [--preset NAME] [--epochs E]
#                   [--actors N] [--faults LIST] [--peer-timeout S] [--runs-dir DIR] [--keep]
#                   [--no-build]
#
# Defaults: 10 runs, 4 faults per run, seed 1, the `smoke` preset, 6 epochs, 2 actors, every
# fault kind, a peer timeout of 8 s (run.peer_timeout_seconds, so that a freeze is found in
# seconds), runs in a fresh temporary directory (removed at the end unless --keep). The seed
# fixes the whole plan (which fault, which process, when), printed with each run; the timing of
# the processes themselves is not seeded, so the same plan lands at slightly different points.
# The fault kinds (--faults, comma-separated):
#   kill    SIGKILL to a live process of a random kind (an actor, the learner, the reward-trainer)
#   term    SIGTERM to one (from outside the launcher, a stop nobody asked for: a crash)
#   freeze  SIGSTOP to one for the peer timeout + 4 s, then SIGCONT (if it is still there)
#   hup     SIGHUP to the launcher (a closed terminal): it must stop with exit 3; then, every
#           second time (once the checkpoint covers an epoch), a damaged epochs.csv (a covered
#           row repeated or lost) must make --resume exit 2 naming the file, and with the file
#           put back the run is resumed with --resume
# A run passes when it finishes with exit 0 and metrics/{epochs,reward,reward_goals}.csv equal
# the reference's, timing and memory columns aside (headers seconds*, *_seconds, *per_s,
# *_mib). The last line is "K faults in M runs: n/M identical"; the exit status is 0 only when
# n = M.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)

runs=10 kills=4 seed=1 preset=smoke epochs=6 actors=2 runs_dir="" keep=0 build=1
faults=kill,term,freeze,hup peer_timeout=8
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) runs=${2:?--runs needs a number}; shift 2 ;;
    --kills) kills=${2:?--kills needs a number}; shift 2 ;;
    --seed) seed=${2:?--seed needs a number}; shift 2 ;;
    --preset) preset=${2:?--preset needs a name}; shift 2 ;;
    --epochs) epochs=${2:?--epochs needs a number}; shift 2 ;;
    --actors) actors=${2:?--actors needs a number}; shift 2 ;;
    --faults) faults=${2:?--faults needs a list}; shift 2 ;;
    --peer-timeout) peer_timeout=${2:?--peer-timeout needs seconds}; shift 2 ;;
    --runs-dir) runs_dir=${2:?--runs-dir needs a directory}; shift 2 ;;
    --keep) keep=1; shift ;;
    --no-build) build=0; shift ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "chaos.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
for v in runs kills seed epochs actors peer_timeout; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "chaos.sh: --$v must be a whole number, not '${!v}'" >&2; exit 2; }
done
[ "$runs" -ge 1 ] || { echo "chaos.sh: --runs must be at least 1" >&2; exit 2; }
IFS=, read -r -a actions <<<"$faults"
for a in "${actions[@]}"; do
  case "$a" in
    kill|term|freeze|hup) ;;
    *) echo "chaos.sh: --faults: unknown fault '$a' (kill, term, freeze, hup)" >&2; exit 2 ;;
  esac
done
[ "${#actions[@]}" -ge 1 ] || { echo "chaos.sh: --faults is empty" >&2; exit 2; }
preset_file="$root/deploy/presets/$preset.toml"
[ -f "$preset_file" ] || { echo "chaos.sh: no preset $preset_file" >&2; exit 2; }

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
# The preset with the short peer timeout (a [run] table added if it has none).
config="$runs_dir/$tag.toml"
if grep -q '^\[run\]' "$preset_file"; then
  sed "s/^\[run\]\$/[run]\npeer_timeout_seconds = $peer_timeout/" "$preset_file" >"$config"
else
  { printf '[run]\npeer_timeout_seconds = %s\n' "$peer_timeout"; cat "$preset_file"; } >"$config"
fi
# Every fault may cost a restart of its kind (a freeze: the frozen one and its waiting peers).
common=(--no-build --config "$config" --epochs "$epochs" --actors "$actors" --runs-dir "$runs_dir"
  --max-restarts $((3 * kills + 2)))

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

echo "reference: an uninterrupted run ($preset, $epochs epochs, $actors actors; faults: $faults)"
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
identical=0 sent=0 hups=0
# The epochs the checkpoint of run directory $1 covers (0 without a checkpoint).
covered_epochs() {
  local m="$1/checkpoints/manifest.json"
  [ -f "$m" ] || { echo 0; return; }
  grep -o '"epoch": *[0-9]*' "$m" | grep -o '[0-9]*$' || echo 0
}
# Damage the rows of epochs.csv that the checkpoint of run directory $1 covers (the n-th
# damage: $2): epoch 0 repeated, or epoch 1 lost. Fails when the checkpoint covers no row.
damage() {
  local f="$1/metrics/epochs.csv" covered
  covered=$(covered_epochs "$1")
  [ "$covered" -ge 1 ] || return 1
  if [ $(($2 % 2)) = 0 ] || [ "$covered" -lt 2 ]; then
    sed -i '2p' "$f"
  else
    sed -i '3d' "$f"
  fi
}
for ((r = 1; r <= runs; r++)); do
  id="$tag-$r"
  dir="$runs_dir/$id"
  # The plan: K (delay in tenths of a second after the previous fault, fault, kind).
  plan=()
  for ((k = 0; k < kills; k++)); do
    plan+=("$((RANDOM % (window / kills + 1) + 2)) ${actions[RANDOM % ${#actions[@]}]} ${kinds[RANDOM % 3]}")
  done
  "$root/deploy/run_local.sh" "${common[@]}" --run-id "$id" >/dev/null 2>"$dir.stderr" &
  launcher=$!
  done_kills=() problems=()
  for step in "${plan[@]}"; do
    read -r tenths fault kind <<<"$step"
    sleep "$((tenths / 10)).$((tenths % 10))"
    kill -0 "$launcher" 2>/dev/null || break
    if [ "$fault" = hup ]; then
      kill -HUP "$launcher" 2>/dev/null || continue
      sent=$((sent + 1)) hups=$((hups + 1))
      # The launcher checkpoints, stops everything and exits 3 (within its stop grace).
      status=0; wait "$launcher" || status=$?
      done_kills+=("launcher/HUP:$status")
      [ "$status" = 3 ] || { problems+=("SIGHUP gave exit $status, not 3"); break; }
      if [ $((hups % 2)) = 0 ] && [ -f "$dir/metrics/epochs.csv" ] &&
        cp "$dir/metrics/epochs.csv" "$dir.epochs.csv" && damage "$dir" "$hups"; then
        status=0
        "$root/deploy/run_local.sh" "${common[@]}" --run-id "$id" --resume >/dev/null \
          2>"$dir.damaged.stderr" || status=$?
        line=$(tail -n 1 "$dir.damaged.stderr")
        done_kills+=("damaged-epochs.csv:$status")
        if [ "$status" != 2 ] || [[ "$line" != *epochs.csv* ]]; then
          problems+=("a damaged epochs.csv gave exit $status: $line")
        fi
        cp "$dir.epochs.csv" "$dir/metrics/epochs.csv"
      fi
      "$root/deploy/run_local.sh" "${common[@]}" --run-id "$id" --resume >/dev/null 2>>"$dir.stderr" &
      launcher=$!
      continue
    fi
    # A process of that kind may be restarting: look for it for up to 5 s.
    pid=""
    for _ in $(seq 50); do
      pid=$(pid_of_kind "$dir" "$kind") && break
      kill -0 "$launcher" 2>/dev/null || break
      sleep 0.1
    done
    [ -n "$pid" ] || continue
    case "$fault" in
      kill) kill -KILL "$pid" 2>/dev/null && done_kills+=("$kind/KILL") ;;
      term) kill -TERM "$pid" 2>/dev/null && done_kills+=("$kind/TERM") ;;
      freeze)
        kill -STOP "$pid" 2>/dev/null && done_kills+=("$kind/STOP")
        # Longer than the peer timeout; by then a waiting peer has had it killed.
        sleep $((peer_timeout + 4))
        kill -CONT "$pid" 2>/dev/null || true ;;
    esac
    sent=$((sent + 1))
  done
  # Every wait has a deadline: 20 reference runs' time plus the restarts' back-off and freezes.
  limit=$((20 * ref_seconds + 120 + kills * (peer_timeout + 4)))
  deadline=$((SECONDS + limit))
  while kill -0 "$launcher" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.2; done
  if [ "${#problems[@]}" -gt 0 ]; then
    kill -TERM "$launcher" 2>/dev/null && { wait "$launcher" || true; }
    verdict="FAILED: ${problems[*]}"
  elif kill -0 "$launcher" 2>/dev/null; then
    kill -TERM "$launcher"; wait "$launcher" || true
    verdict="HUNG (stopped after $limit s)"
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
  echo "run $r/$runs: faults ${done_kills[*]:-none}; $restarts restarts; $verdict"
done
echo "$sent faults in $runs runs: $identical/$runs identical ($((SECONDS - start)) s)"
[ "$identical" = "$runs" ]
