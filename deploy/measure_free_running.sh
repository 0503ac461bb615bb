#!/usr/bin/env bash
# Free-running throughput at 1, 2, 4 and 6 actors (or the counts given): runs the
# `free-throughput` preset (or --preset NAME) once per count and prints, from the logs, the
# episodes and env steps per second the actors produced, the episodes the learner stored and
# skipped, its updates per second and its peak resident memory.
#
#   deploy/measure_free_running.sh [--preset NAME] [COUNT…]
set -uo pipefail
cd "$(dirname "$0")/.."
preset=free-throughput
if [ "${1:-}" = "--preset" ]; then preset="$2"; shift 2; fi
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(1 2 4 6)
cargo build --release --workspace --bins -q || exit 2
secs() { date -d "$1" +%s.%N; }
printf '%-7s %10s %12s %14s %9s %9s %10s %12s\n' actors episodes "episodes/s" "env steps/s" stored skipped "updates/s" "learner MiB"
for n in "${counts[@]}"; do
  id="measure-free-$n-$$"
  deploy/run_local.sh --no-build --preset "$preset" --free-running --actors "$n" --run-id "$id" \
    >/dev/null 2>&1 || { echo "run $id failed: see runs/$id/logs" >&2; continue; }
  d="runs/$id"
  total=0; first=""; last=""
  for ((k = 0; k < n; k++)); do
    log="$d/logs/actor-$k.log"
    p=$(grep -o 'published=[0-9]*' "$log" | tail -1 | cut -d= -f2)
    total=$((total + ${p:-0}))
    s=$(secs "$(grep -m1 'actor started' "$log" | cut -d' ' -f1)")
    e=$(secs "$(grep 'actor stopped' "$log" | tail -1 | cut -d' ' -f1)")
    first=$(awk -v a="${first:-$s}" -v b="$s" 'BEGIN { print (b < a ? b : a) }')
    last=$(awk -v a="${last:-$e}" -v b="$e" 'BEGIN { print (b > a ? b : a) }')
  done
  wall=$(awk -v a="$first" -v b="$last" 'BEGIN { print b - a }')
  row=$(tail -1 "$d/metrics/epochs.csv")
  hdr=$(head -1 "$d/metrics/epochs.csv")
  field() { echo "$hdr" | tr ',' '\n' | grep -nx "$1" | cut -d: -f1; }
  stored=$(echo "$row" | cut -d, -f"$(field episodes)")
  ups=$(echo "$row" | cut -d, -f"$(field updates_per_s)")
  skipped=$(grep -o 'episodes_skipped=[0-9]*' "$d/logs/learner-0.log" | tail -1 | cut -d= -f2)
  peak=$(grep -o 'peak_rss_mib=[0-9.]*' "$d/logs/learner-0.log" | tail -1 | cut -d= -f2)
  printf '%-7s %10s %12.1f %14.0f %9s %9s %10.2f %12.0f\n' "$n" "$total" \
    "$(awk -v t="$total" -v w="$wall" 'BEGIN { print t / w }')" \
    "$(awk -v t="$total" -v w="$wall" 'BEGIN { print 50 * t / w }')" \
    "$stored" "${skipped:-0}" "$ups" "${peak:-0}"
done
echo "method: one run per actor count; episodes = sum of the actors' published counts;" \
  "rates over the span from the first actor start to the last actor stop (evaluation included);" \
  "updates/s = the learner's updates over its update time." >&2
