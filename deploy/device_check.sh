#!/usr/bin/env bash
# The device check: measure in one go, on the machine at hand, what docs/compute.md describes and docs/results.md records —
# the GPU parity tests, the DDPG update, hindsight scoring and reward-training benches on the
# device, seconds per lock-step cycle (`--preset cycle-timing`), the CPU update at 1…N threads
# (one pass against gradient shards) and PyTorch at the same thread counts and on CUDA.
#
#   deploy/device_check.sh pack [--no-archive]
#       Build the release binaries with --features wgpu (roles, launcher, parity tests, benches,
#       matmul probe) and collect them, stripped, in target/device-kit/ with the PyTorch
#       baseline and Debian's libvulkan1 package, then archive it as target/device-kit.tar.xz
#       (its size: docs/results.md#device-check-2026-12-16): a kit to copy to a machine without cargo. --no-archive: the folder only (to
#       run the check here; the archive takes minutes).
#   deploy/device_check.sh run [--device D] [--out DIR] [--budget SECONDS] [--quick]
#                              [--phases LIST]
#       Run the phases with the kit's binaries, each under its own deadline and all within the
#       budget (default 480 s); a phase that fails or runs out of time is reported as such and
#       the next one starts. Writes DIR/summary.md (each phase's status and figures),
#       DIR/device_check.log (everything) and DIR/cycle_epochs.csv; default DIR
#       runs/device-check-<time>. D: wgpu (default), wgpu:N, wgpu-cpu (Mesa's lavapipe: to try
#       the check on a machine without a GPU) or cpu (the CPU phases only). --quick: two
#       iterations, B = 32 on the device, the benches' smoke passes, no cycle timing (a dry run
#       of the script, as CI runs it on lavapipe). LIST: comma-separated, from info,parity,ddpg,cycle,cpu,torch,hindsight,reward,
#       matmul (the default order: the figures the issue asks for first).
#
# Exit status: 0 when every phase asked for ran and passed, 1 when one failed, timed out or was
# skipped for want of budget, 2 for bad usage or a missing kit.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
kit="$root/target/device-kit"
die() { echo "device_check.sh: $*" >&2; exit 2; }

# ---------------------------------------------------------------------------------------------
pack() {
  local archive=1
  case "${1:-}" in
    "") ;;
    --no-archive) archive=0 ;;
    *) die "pack: unknown argument $1 (only --no-archive)" ;;
  esac
  command -v cargo >/dev/null || die "pack needs cargo"
  cd "$root" || exit 2
  local json
  json=$(mktemp)
  echo "building with --features wgpu (a first build takes long: burn's cubecl, wgpu, naga)…" >&2
  cargo build --release --workspace --bins --features wgpu -q || die "cargo build failed"
  cargo test --release --workspace --features wgpu --test gpu_parity --no-run \
    --message-format=json -q >"$json" || die "building the parity tests failed"
  # Always the whole workspace: a single package's build unifies other features and rebuilds burn.
  cargo bench --workspace --features wgpu --bench ddpg_update --bench hindsight_scoring \
    --bench reward_epoch --no-run --message-format=json -q >>"$json" ||
    die "building the benches failed"
  cargo build --release --workspace --features wgpu --example matmul_probe \
    --message-format=json -q >>"$json" || die "building the matmul probe failed"
  rm -rf "$kit" "$kit.tar.xz"
  mkdir -p "$kit/bin" "$kit/bench" "$kit/deb"
  for b in imagine-launch imagine-config imagine-actor imagine-learner imagine-reward-trainer; do
    cp "target/release/$b" "$kit/bin/"
  done
  # Test and bench executables by target name; the two parity tests share one, so the package
  # names them apart.
  python3 - "$json" "$kit/bin" <<'EOF' || die "collecting the test and bench binaries failed"
import json, shutil, sys
want = {("imagine-learner", "gpu_parity"): "gpu_parity_learner",
        ("imagine-reward-trainer", "gpu_parity"): "gpu_parity_reward",
        ("imagine-learner", "ddpg_update"): "ddpg_update",
        ("imagine-learner", "hindsight_scoring"): "hindsight_scoring",
        ("imagine-reward-trainer", "reward_epoch"): "reward_epoch",
        ("imagine-learner", "matmul_probe"): "matmul_probe"}
found = {}
for line in open(sys.argv[1]):
    m = json.loads(line)
    if m.get("reason") != "compiler-artifact" or not m.get("executable"):
        continue
    for (p, t), name in want.items():
        if t == m["target"]["name"] and f"#{p}@" in m["package_id"]:
            found[name] = m["executable"]
missing = sorted(set(want.values()) - set(found))
if missing:
    sys.exit(f"not built: {', '.join(missing)}")
for name, exe in found.items():
    shutil.copy(exe, f"{sys.argv[2]}/{name}")
EOF
  rm -f "$json"
  strip "$kit"/bin/* 2>/dev/null || echo "strip not found: the kit stays unstripped" >&2
  # Only what the repository lacks: the scripts under learner/benches/ travel with the tree.
  local baseline="${IMAGINE_TORCH_BASELINE:-$root/../shared/bench}/torch_ddpg.py"
  if [ -f "$baseline" ]; then
    cp "$baseline" "$kit/bench/"
  else
    echo "no PyTorch baseline at $baseline (IMAGINE_TORCH_BASELINE): the torch phase will skip" >&2
  fi
  # The Vulkan loader, for a machine whose image lacks it (unpacked there with dpkg -x).
  (cd "$kit/deb" && apt-get download -q libvulkan1 >/dev/null 2>&1) ||
    echo "apt-get download libvulkan1 failed: the kit has no Vulkan loader" >&2
  {
    echo "built $(date -u +%FT%TZ) on $(uname -n), $(git -C "$root" describe --always --dirty)"
    echo "features: wgpu (burn wgpu + fusion + autotune)"
    (cd "$kit" && du -b bin/* bench/* deb/* 2>/dev/null)
  } >"$kit/MANIFEST.txt"
  if [ "$archive" = 0 ]; then
    echo "kit: $kit ($(du -sh "$kit" | cut -f1)); run it with: deploy/device_check.sh run" >&2
    return
  fi
  # One archive to carry: the binaries share most of their code (burn, cubecl, wgpu), so a
  # dictionary larger than one binary stores it about once (the sizes and the time it took:
  # docs/results.md#device-check-2026-12-16). xz, since every Linux has it or Python's lzma to read it.
  echo "compressing the kit ($(du -sh "$kit" | cut -f1))…" >&2
  tar -C "$kit" -cf - MANIFEST.txt bin bench deb |
    xz -T1 --lzma2=preset=6,dict=1GiB >"$kit.tar.xz.part" || die "compressing the kit failed"
  mv "$kit.tar.xz.part" "$kit.tar.xz"
  echo "kit: $kit and $kit.tar.xz ($(du -sh "$kit.tar.xz" | cut -f1)); run it with:" \
    "deploy/device_check.sh run" >&2
}

# The kit's directory, unpacked from target/device-kit.tar.xz when only the archive is here.
unpack() {
  [ -x "$kit/bin/ddpg_update" ] && return 0
  [ -f "$kit.tar.xz" ] || die "no kit at $kit or $kit.tar.xz: run deploy/device_check.sh pack first"
  echo "unpacking $kit.tar.xz…" >&2
  mkdir -p "$kit"
  if command -v xz >/dev/null; then
    xz -dc "$kit.tar.xz" | tar -C "$kit" -xf - || die "unpacking $kit.tar.xz failed"
  else
    python3 -c 'import sys, tarfile; tarfile.open(sys.argv[1], "r:xz").extractall(sys.argv[2])' \
      "$kit.tar.xz" "$kit" || die "unpacking $kit.tar.xz failed"
  fi
}

# ---------------------------------------------------------------------------------------------
device=wgpu
out=""
budget=480
quick=0
phases="info,parity,ddpg,cycle,cpu,torch,hindsight,reward,matmul"

log() { echo "$*" | tee -a "$out/device_check.log"; }
left() { echo $((deadline - $(date +%s))); }

# run_phase NAME LIMIT CMD…: the command's output into the log and the phase's section of the
# summary (its lines matching the phase's filter), under min(LIMIT, the budget left).
status=0
run_phase() {
  local name=$1 limit=$2
  shift 2
  local rest
  rest=$(left)
  if [ "$rest" -lt 15 ]; then
    echo "| $name | skipped: budget spent |" >>"$out/status.tmp"
    log "## $name: skipped, budget spent"
    status=1
    return
  fi
  [ "$limit" -gt "$rest" ] && limit=$rest
  log "## $name (limit ${limit}s): $*"
  local t0 rc
  t0=$(date +%s)
  # timeout signals its whole process group, so a phase's children (the run's roles) go too;
  # a phase that is a function of this script runs in a bash that has it exported.
  if declare -F "$1" >/dev/null; then
    timeout --kill-after=10 "$limit" bash -c '"$@"' _ "$@" >"$out/$name.tmp" 2>&1
  else
    timeout --kill-after=10 "$limit" "$@" >"$out/$name.tmp" 2>&1
  fi
  rc=$?
  cat "$out/$name.tmp" >>"$out/device_check.log"
  local took=$(($(date +%s) - t0)) verdict
  case $rc in
    0) verdict="ok" ;;
    124 | 137) verdict="timed out after ${took}s"; status=1 ;;
    *) verdict="failed (exit $rc)"; status=1 ;;
  esac
  log "## $name: $verdict (${took}s)"
  echo "| $name | $verdict | ${took} s |" >>"$out/status.tmp"
  {
    echo
    echo "### $name: $verdict"
    echo
    echo '```'
    echo "\$ $*"
    grep -E "${filter[$name]:-.}" "$out/$name.tmp" | tail -n 60
    echo '```'
  } >>"$out/sections.tmp"
  rm -f "$out/$name.tmp"
}

# The lines each phase contributes to the summary.
declare -A filter=(
  [info]='.'
  [parity]='max rel|rel [0-9]|step error|flips|test result|panicked|error'
  [ddpg]='^#|^ *[0-9]+ '
  [cpu]='^ *[0-9]+ |^# '
  [torch]='^torch|^#|Error|error'
  [hindsight]='.'
  [reward]='.'
  [matmul]='.'
  [cycle]='.'
)

# A phase that does not apply here (a device phase with --device cpu, the cycle with --quick).
not_run() {
  echo "| $1 | not run: $([ "$1" = cycle ] && echo "--quick" || echo "--device cpu") |" >>"$out/status.tmp"
}

# Vulkan on a machine whose image has no loader, or no ICD file where the loader looks.
vulkan_setup() {
  if ! ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1' >/dev/null; then
    for f in "$kit"/deb/*.deb; do
      [ -f "$f" ] && dpkg -x "$f" / && log "unpacked $(basename "$f") (no libvulkan.so.1 here)"
    done
    ldconfig
  fi
  # NVIDIA's ICD file may sit only under the driver's own folder (a container's mount).
  local icd
  if [ "$device" != wgpu-cpu ] &&
    ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
    for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json \
      /usr/local/nvidia/etc/vulkan/icd.d/nvidia_icd.json; do
      if [ -f "$icd" ]; then
        export VK_DRIVER_FILES=$icd
        log "VK_DRIVER_FILES=$icd (no NVIDIA ICD file in /usr/share/vulkan/icd.d)"
        break
      fi
    done
  fi
}

info() {
  echo "date: $(date -u +%FT%TZ)"
  echo "kit: $(head -1 "$kit/MANIFEST.txt")"
  echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores"
  echo "avx512f: $(grep -qw avx512f /proc/cpuinfo && echo yes || echo no)"
  command -v nvidia-smi >/dev/null &&
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  echo "libvulkan: $(ldconfig -p 2>/dev/null | grep -m1 'libvulkan\.so\.1' | sed 's/.*=> //')"
  echo "ICD files: $(ls /usr/share/vulkan/icd.d/ /etc/vulkan/icd.d/ 2>/dev/null | tr '\n' ' ')"
  echo "VK_DRIVER_FILES: ${VK_DRIVER_FILES:-unset}"
  if command -v vulkaninfo >/dev/null; then
    vulkaninfo --summary 2>/dev/null | grep -E 'deviceName|deviceType|driverName|apiVersion'
  fi
  command -v python3 >/dev/null &&
    python3 -c 'import torch; print("torch", torch.__version__, "cuda" if torch.cuda.is_available() else "no cuda")' 2>&1 | tail -n 1
  return 0
}

parity() {
  local rc=0
  IMAGINE_PARITY_DEVICE=$device "$kit/bin/gpu_parity_learner" --nocapture --test-threads 1 || rc=1
  IMAGINE_PARITY_DEVICE=$device "$kit/bin/gpu_parity_reward" --nocapture --test-threads 1 || rc=1
  return $rc
}

# Seconds per lock-step cycle: the cycle-timing preset on the device; epoch 4's row.
cycle() {
  local id
  id="device-check-$(date +%s)-$$"
  # The run's directory stays in runs/ (many files); its epochs.csv comes to the output.
  local dir="$root/runs/$id" f
  if ! IMAGINE_REPO="$root" "$kit/bin/imagine-launch" --preset cycle-timing --device "$device" \
    --run-id "$id" --runs-dir "$root/runs"; then
    for f in "$dir"/logs/launcher.log "$dir"/logs/learner-* "$dir"/logs/reward-trainer-*; do
      [ -f "$f" ] && { echo "--- tail of $f"; tail -n 15 "$f"; }
    done
    return 1
  fi
  cp "$dir/metrics/epochs.csv" "$out/cycle_epochs.csv"
  python3 - "$out/cycle_epochs.csv" <<'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
r, prev = rows[-1], rows[-2]
cycles = int(r["cycles"]) - int(prev["cycles"])
updates = int(r["updates"]) - int(prev["updates"])
f = lambda k: float(r[k])
print(f"epoch {r['epoch']}: {cycles} cycles, {updates} updates, {r['known_goals']} known goals")
print(f"seconds per cycle: {f('epoch_seconds') / cycles:.3f} "
      f"(rollout {f('seconds_rollout') / cycles:.3f}, trainer {f('seconds_trainer') / cycles:.3f}, "
      f"updates incl. hindsight {f('seconds_update') / cycles:.3f})")
print(f"per update: DDPG {(f('seconds_update') - f('seconds_hindsight')) / updates * 1e3:.1f} ms, "
      f"hindsight {f('seconds_hindsight') / updates * 1e3:.1f} ms")
EOF
}

# `pin T CMD…`: CMD on the first T cores (taskset), so a thread count is also a core count.
pin() {
  local t=$1
  shift
  if command -v taskset >/dev/null; then taskset -c "0-$((t - 1))" "$@"; else "$@"; fi
}

# The CPU update at 1, 2, 4, 8, 16 threads on as many cores (up to the cores here): one pass
# with concurrent steps against gradient shards (6, and one per thread above 6).
cpu() {
  local t n=$(nproc) iters=10 rc=0
  [ "$quick" = 1 ] && iters=2
  echo "#     B variant          prep    target     actor    critic   polyak  total min  total med  cpu/upd (ms)"
  for t in 1 2 4 8 16; do
    [ "$t" -gt "$n" ] && break
    local b=(--bench --batch 1536 --iters "$iters" --warmup 2 --threads "$t")
    echo "# $t cores"
    pin "$t" "$kit/bin/ddpg_update" "${b[@]}" --variant host+concurrent | grep -E '^ *[0-9]+ ' || rc=1
    pin "$t" "$kit/bin/ddpg_update" "${b[@]}" --variant host+shards --shards 6 | grep -E '^ *[0-9]+ ' || rc=1
    if [ "$t" -gt 6 ]; then
      pin "$t" "$kit/bin/ddpg_update" "${b[@]}" --variant host+shards --shards "$t" | grep -E '^ *[0-9]+ ' |
        sed "s/host+shards /host+shards($t)/" || rc=1
    fi
  done
  return $rc
}

torch_phase() {
  [ -f "$kit/bench/torch_ddpg.py" ] || { echo "no torch_ddpg.py in the kit"; return 1; }
  local t n=$(nproc) iters=10 rc=0
  [ "$quick" = 1 ] && iters=2
  local py=(python3 learner/benches/torch_ddpg_imagine.py --baseline-dir "$kit/bench" --iters "$iters")
  for t in 1 2 4 8 16; do
    [ "$t" -gt "$n" ] && break
    pin "$t" "${py[@]}" --threads "$t" --batch 1536 || rc=1
  done
  if python3 -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null; then
    "${py[@]}" --device cuda --batch 1536 --batch 256 || rc=1
  fi
  return $rc
}

# flex's matmuls next to MKL's, on one thread, on all, and one single-thread copy per core
# (how the gradient shards use the cores).
matmul() {
  local rc=0
  "$kit/bin/matmul_probe" 1 || rc=1
  if [ "$(nproc)" -gt 1 ]; then
    "$kit/bin/matmul_probe" "$(nproc)" || rc=1
    "$kit/bin/matmul_probe" "$(nproc)" --per-core || rc=1
  fi
  return $rc
}

run() {
  while [ $# -gt 0 ]; do
    case "$1" in
      --device) device=${2:?--device needs a value}; shift 2 ;;
      --out) out=${2:?--out needs a directory}; shift 2 ;;
      --budget) budget=${2:?--budget needs seconds}; shift 2 ;;
      --quick) quick=1; shift ;;
      --phases) phases=${2:?--phases needs a list}; shift 2 ;;
      *) die "unknown argument $1 (see the comment at the top of this script)" ;;
    esac
  done
  [[ "$budget" =~ ^[0-9]+$ ]] || die "--budget $budget: expected whole seconds"
  case "$device" in cpu | wgpu | wgpu:[0-9]* | wgpu-cpu) ;;
    *) die "--device $device: expected cpu, wgpu, wgpu:N or wgpu-cpu (the kit is built with wgpu)" ;;
  esac
  local p
  for p in ${phases//,/ }; do
    [[ -n "${filter[$p]:-}" ]] || die "--phases: unknown phase $p"
  done
  unpack
  [ -n "$out" ] || out="$root/runs/device-check-$(date +%Y%m%d-%H%M%S)"
  mkdir -p "$out" || die "cannot create $out"
  out=$(cd "$out" && pwd)
  # The phases read the repository's scripts (learner/benches/) and presets from its root.
  cd "$root" || exit 2
  : >"$out/device_check.log"
  : >"$out/status.tmp"
  : >"$out/sections.tmp"
  deadline=$(($(date +%s) + budget))
  export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
  chmod 700 "$XDG_RUNTIME_DIR"
  [ "$device" != cpu ] && vulkan_setup
  local iters=20 warm=3 batches=(--batch 1536 --batch 256) full=(--bench)
  # Quick: one small batch (every new shape is compiled and autotuned first: minutes on
  # lavapipe) and the benches' own smoke passes.
  [ "$quick" = 1 ] && { iters=2; warm=1; batches=(--batch 32); full=(); }
  export -f info parity cycle cpu torch_phase matmul pin log left
  export kit root out device quick deadline
  local dev=(--device "$device")
  local gpu=1
  [ "$device" = cpu ] && gpu=0
  for p in ${phases//,/ }; do
    case $p in
      info) run_phase info 30 info ;;
      parity) if [ $gpu = 1 ]; then run_phase parity 240 parity; else not_run parity; fi ;;
      ddpg) if [ $gpu = 1 ]; then
          run_phase ddpg 180 "$kit/bin/ddpg_update" --bench "${dev[@]}" \
            "${batches[@]}" --iters "$iters" --warmup "$warm"
        else not_run ddpg; fi ;;
      cycle) if [ $quick = 0 ]; then run_phase cycle 300 cycle; else not_run cycle; fi ;;
      cpu) run_phase cpu 180 cpu ;;
      torch) run_phase torch 150 torch_phase ;;
      hindsight) if [ $gpu = 1 ]; then
          run_phase hindsight 120 "$kit/bin/hindsight_scoring" "${full[@]}" "${dev[@]}"
        else
          run_phase hindsight 120 "$kit/bin/hindsight_scoring" "${full[@]}"
        fi ;;
      reward) run_phase reward 120 "$kit/bin/reward_epoch" "${full[@]}" "${dev[@]}" ;;
      matmul) run_phase matmul 120 matmul ;;
    esac
  done
  {
    echo "# Device check: $device, $(date -u +%F)"
    echo
    echo "Machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores$(command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name --format=csv,noheader | sed 's/^/; GPU: /' | head -1)."
    echo "Kit: $(head -1 "$kit/MANIFEST.txt"). Budget ${budget} s$([ $quick = 1 ] && echo ', --quick')."
    echo
    echo "| phase | result | took |"
    echo "|---|---|---|"
    cat "$out/status.tmp"
    cat "$out/sections.tmp"
  } >"$out/summary.md"
  rm -f "$out/status.tmp" "$out/sections.tmp"
  echo "summary: $out/summary.md" >&2
  return $status
}

case "${1:-}" in
  pack) shift; [ $# -le 1 ] || die "pack takes one option at most (--no-archive)"; pack "$@" ;;
  run) shift; run "$@"; exit $? ;;
  *) die "usage: deploy/device_check.sh pack | run [--device D] [--out DIR] [--budget S] [--quick] [--phases LIST]" ;;
esac
