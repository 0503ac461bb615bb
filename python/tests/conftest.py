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
