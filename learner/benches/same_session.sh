#!/bin/bash
# Same-session comparison for the DDPG update's entries of docs/results.md (#ddpg-engineering,
# #ddpg-update-2026-12-15; design: docs/ddpg.md): alternate the burn bench (all variants) and the
# PyTorch reference three times, with 2 rayon/torch threads and then 1. Needs `pip install torch`.
# Optional argument: the ddpg_update bench binary of an older build (e.g. old main's
# target/release/deps/ddpg_update-*), timed in the same rounds as "old".
cd "$(dirname "$0")/../.."
old="${1:-}"
cargo bench -p imagine-learner --bench ddpg_update --no-run 2>/dev/null
for th in 2 1; do
for r in 1 2 3; do
  echo "## round $r threads $th $(uptime)"
  cargo bench -q -p imagine-learner --bench ddpg_update -- --threads $th --iters 10 --warmup 3 | grep -E "^ *(1536|256) " | sed "s/^/ours th=$th /"
  if [ -n "$old" ]; then
    "$old" --bench --threads $th --iters 10 --warmup 3 | grep -E "^ *(1536|256) " | sed "s/^/old th=$th /"
  fi
  python3 learner/benches/torch_ddpg_imagine.py --iters 10 --threads $th 2>&1 | grep "^torch" | sed "s/^/th=$th /"
done
done
echo "## end $(uptime)"
