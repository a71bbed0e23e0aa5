"""Shared fixtures: the repository's root, its scenarios, and the `bcbf` command to compare with."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def bcbf_bin() -> Path:
    """The `bcbf` command: $BCBF_BIN, else the workspace's release build (built if missing)."""
    given = os.environ.get("BCBF_BIN")
    if given:
        return Path(given)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    binary = target / "release" / "bcbf"
    if not binary.exists():
        subprocess.run(
            ["cargo", "build", "--release", "-p", "bcbf-cli"], cwd=ROOT, check=True
        )
    return binary


def run_cli(bcbf_bin: Path, *args: str) -> subprocess.CompletedProcess:
    """Runs the command; its exit status is the caller's to judge."""
    return subprocess.run(
        [str(bcbf_bin), *args], cwd=ROOT, capture_output=True, text=True, check=False
    )
