"""Shared fixtures: the `playground` binary of the same checkout (for comparisons with Rust)."""

import os
import pathlib

import pytest


@pytest.fixture(scope="session")
def playground_bin() -> str:
    """The `playground` CLI: $PLAYGROUND_BIN, else target/release/playground of this checkout."""
    path = os.environ.get("PLAYGROUND_BIN") or str(
        pathlib.Path(__file__).resolve().parents[2] / "target" / "release" / "playground"
    )
    if not os.access(path, os.X_OK):
        pytest.fail(f"{path}: no playground binary (build it: cargo build --release -p imagine-tools)")
    return path


@pytest.fixture(scope="session")
def run_checkpoint():
    """The checkpoint directory of a real run: a `smoke` run of this checkout's binaries
    (`deploy/run_local.sh --no-build`, a few seconds), removed afterwards."""
    import shutil
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[2]
    run_id = f"python-agent-{os.getpid()}"
    out = subprocess.run(
        [str(root / "deploy/run_local.sh"), "--no-build", "--preset", "smoke", "--actors", "2",
         "--run-id", run_id],
        cwd=root, capture_output=True, text=True, timeout=600,
    )
    run_dir = root / "runs" / run_id
    if out.returncode != 0:
        pytest.fail(f"the smoke run for a checkpoint failed ({out.returncode}):\n{out.stderr[-3000:]}")
    yield run_dir / "checkpoints"
    shutil.rmtree(run_dir, ignore_errors=True)
