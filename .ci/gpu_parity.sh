#!/usr/bin/env bash
# GPU-path parity tests without a GPU: the learner's DDPG update and hindsight scoring and the
# reward-trainer's training batch, on flex and on wgpu's software Vulkan adapter (Mesa's
# lavapipe, `learner.device = "wgpu-cpu"`), compared within the tolerances the tests state.
# Installs Debian's mesa-vulkan-drivers and libvulkan1 (apt-get, as root) when missing. Builds
# the `wgpu` feature into the default target directory (a second feature set beside the CPU
# build: budget a long first build); also type-checks the `cuda` feature when
# IMAGINE_CHECK_CUDA=1 (DOCS_RS=1 skips the LLVM download cubecl-cuda would need).
set -euo pipefail
cd "$(dirname "$0")/.."
have_lavapipe() {
  ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 &&
    ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1' >/dev/null
}
if ! have_lavapipe; then
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q mesa-vulkan-drivers libvulkan1
fi
# Mesa complains on every start without a valid runtime directory.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d)
  chmod 700 "$XDG_RUNTIME_DIR"
  export XDG_RUNTIME_DIR
fi
cargo test --release --workspace --features wgpu --test gpu_parity -- --nocapture
if [ "${IMAGINE_CHECK_CUDA:-0}" = 1 ]; then
  DOCS_RS=1 cargo check --release --workspace --features cuda
fi
