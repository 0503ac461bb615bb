#!/usr/bin/env bash
# Launch an IMAGINE run on this machine: N actor processes, the learner and the reward-trainer,
# talking over iceoryx2 shared memory.
#
#   deploy/run_local.sh [--preset NAME | --config FILE] [--actors N] [--epochs E] [--seed S]
#                       [--run-id ID] [--runs-dir DIR] [--resume] [--free-running]
#                       [--device D] [--no-build] [--max-restarts K] [--stop-grace SECONDS]
#
# This script only builds the release binaries (skipped with --no-build) and execs
# target/release/imagine-launch (deploy/launcher/), which does the rest: see its --help and
# docs/processes.md for the options, the exit statuses and the files of a run.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
launcher="$root/target/release/imagine-launch"

build=1
features=()
args=()
# A GPU device needs binaries built with its burn backend (the default build is CPU only).
device_features() {
  case "$1" in
    cuda|cuda:*) features=(--features cuda) ;;
    wgpu|wgpu:*|wgpu-cpu) features=(--features wgpu) ;;
    *) features=() ;;
  esac
}
while [ $# -gt 0 ]; do
  case "$1" in
    --no-build) build=0; shift ;;
    # --device sets learner.device and reward.device (the launcher passes it to imagine-config,
    # which checks the value); here it only picks the build's features.
    --device) device_features "${2:?--device needs a value}"; args+=("$1" "$2"); shift 2 ;;
    --device=*) device_features "${1#--device=}"; args+=("$1"); shift ;;
    -h|--help) [ -x "$launcher" ] && build=0; args+=("$1"); shift ;;
    # Values are passed on whole, so a value that looks like --no-build stays a value.
    --*=*) args+=("$1"); shift ;;
    --resume|--free-running) args+=("$1"); shift ;;
    --*) args+=("$1"); [ $# -gt 1 ] && { args+=("$2"); shift; }; shift ;;
    *) args+=("$1"); shift ;;
  esac
done

if [ "$build" = 1 ]; then
  echo "building (release${features[1]:+, --features ${features[1]}})…" >&2
  (cd "$root" && cargo build --release --workspace --bins "${features[@]}" -q) || {
    echo "run_local.sh: build failed" >&2
    exit 2
  }
fi
# The launcher keeps the current directory: relative --config and --runs-dir paths are the
# caller's. IMAGINE_REPO tells it where the presets and the default runs/ are.
IMAGINE_REPO="$root" exec "$launcher" "${args[@]}"
