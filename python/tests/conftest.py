"""Shared fixtures of the Python package's tests (run by scripts/test.sh)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: A small, fast config: 32×32 frames, short episodes that end by the
#: horizon and by collisions, so tests cross episode ends.
SMALL = {"camera": {"width": 32, "height": 32}, "reward": {"horizon_steps": 40, "max_collisions": 8}}


def colonav_cli() -> Path | None:
    """The `colonav` binary: $COLONAV_CLI, else the workspace's target dir."""
    env = os.environ.get("COLONAV_CLI")
    if env:
        return Path(env)
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    for profile in ("debug", "release"):
        p = target / profile / "colonav"
        if p.exists():
            return p
    found = shutil.which("colonav")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def cli():
    """Runs the `colonav` CLI; returns (exit code, stderr). Skips if it was not built
    (scripts/test.sh builds it before the Python tests and sets $COLONAV_CLI)."""
    exe = colonav_cli()
    if exe is None or not exe.exists():
        pytest.skip("the colonav CLI is not built (cargo build -p colonav-actors)")

    def run(*args: str, cwd: Path | None = None) -> tuple[int, str]:
        o = subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd, timeout=600)
        return o.returncode, o.stderr

    return run


@pytest.fixture
def small():
    return {k: dict(v) for k, v in SMALL.items()}
