#!/usr/bin/env bash
# Launch an IMAGINE run on this machine.
#
# Status: the distributed actor / learner / reward-trainer system is not built yet (see the
# README's "Status" section). Until it is, this script builds the project in release mode and
# runs what exists end to end: it replays the authors' reference scenarios through our
# Playground and prints the goal-imagination summary, so a fresh clone can check its build.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace
bin=target/release/playground
if "$bin" --help | grep -q imagine; then
  "$bin" imagine --variant cgh --seed 0 | tail -n 1
fi
echo "train/test/extra goals: $("$bin" goals --split train | wc -l)/$("$bin" goals --split test | wc -l)/$("$bin" goals --split extra | wc -l)"
echo "run_local.sh: the actor/learner/reward-trainer processes do not exist yet; nothing to launch." >&2
exit 3
