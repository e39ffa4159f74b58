"""Shared test helpers: the real captures in ../shared/data (skipped when absent) and the CLI as a process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("LOPF_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared(relpath: str) -> Path:
    """A file of the real captures, or skip the test when the captures are not here."""
    path = SHARED / relpath
    if not path.exists():
        pytest.skip(f"real capture {relpath} not present in {SHARED}")
    return path


def run_lopf(*args: str, cwd: Path | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """Run the CLI as a user would: a separate process of this interpreter."""
    proc = subprocess.run(
        [sys.executable, "-m", "lopf", *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"lopf {' '.join(map(str, args))} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def sorted_xyz(points: np.ndarray) -> np.ndarray:
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)
    return xyz[np.lexsort(xyz.T[::-1])]
