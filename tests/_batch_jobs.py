"""Job functions for tests/test_batch.py, in a module of their own so that Dask workers import them."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np

from goatlab.fit.fit_dir import FitResult, FitSource, write_fit_dir

TETRA_VERTICES = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def tiny_fit(goat_id: str = "g", frame_id: str = "f") -> FitResult:
    """A fit of no model in particular (2 betas, 3 joints)."""
    return FitResult(np.array([0.5, -1.0]), np.zeros((3, 3)), np.array([0.1, 0.2, 0.3]), 1.0,
                     FitSource("scan.ply", goat_id, frame_id), metrics={"chamfer": 1.5}, timings_s={"total": 0.1})  # fmt: skip


def echo_fit(out_dir: Path, value: int, fail: bool = False) -> int:
    """Write a tiny fit folder and return ``2 * value``; with ``fail``, write half of it and raise."""
    if fail:
        (out_dir / "rest.ply").write_bytes(b"half")
        raise ValueError(f"bad scan {value}")
    write_fit_dir(out_dir, tiny_fit(frame_id=str(value)), TETRA_VERTICES, TETRA_VERTICES, TETRA_FACES)
    return 2 * value


def write_then_die(out_dir: Path) -> None:
    """Write a whole fit folder, then die as a killed process does (no cleanup, no rename)."""
    write_fit_dir(out_dir, tiny_fit(), TETRA_VERTICES, TETRA_VERTICES, TETRA_FACES)
    os.kill(os.getpid(), signal.SIGKILL)
