"""Shared fixtures: the demo pair shipped in the repository, the pose-error metric, and where the
CLI is."""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import pytest

import dfc

REPO = Path(__file__).resolve().parents[3]
DEMO = REPO / "tests" / "data" / "demo"
SOURCE_PLY = DEMO / "cloud_bin_1.ply"
TARGET_PLY = DEMO / "cloud_bin_0.ply"


def ticks_during(call: Callable[[], Any]) -> tuple[Any, float, int]:
    """Runs ``call()`` while another Python thread counts as fast as it can: returns the call's
    result, its wall time in seconds, and how many ticks the counter made meanwhile (frozen, a
    handful at most, if the call held the GIL)."""
    ticks = 0
    stop = threading.Event()

    def count() -> None:
        nonlocal ticks
        while not stop.is_set():
            ticks += 1

    counter = threading.Thread(target=count)
    counter.start()
    try:
        time.sleep(0.05)
        before = ticks
        t0 = time.perf_counter()
        result = call()
        call_s = time.perf_counter() - t0
        during = ticks - before
    finally:
        stop.set()
        counter.join()
    return result, call_s, during


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(RE degrees, TE metres), the 3DMatch convention."""
    cos = (np.trace(estimate[:3, :3].T @ truth[:3, :3]) - 1.0) / 2.0
    re = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
    te = float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]))
    return re, te


def dfc_cli() -> Optional[Path]:
    """The dfc CLI: $DFC_CLI, else target/release/dfc or target/debug/dfc if built, else None."""
    env = os.environ.get("DFC_CLI")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        exe = REPO / "target" / profile / "dfc"
        if exe.exists():
            return exe
    return None


@pytest.fixture(scope="session")
def source() -> np.ndarray:
    return dfc.read_ply(SOURCE_PLY)


@pytest.fixture(scope="session")
def target() -> np.ndarray:
    return dfc.read_ply(TARGET_PLY)


@pytest.fixture(scope="session")
def gt() -> np.ndarray:
    return np.loadtxt(DEMO / "gt.txt").reshape(4, 4)


@pytest.fixture(scope="session")
def indoor(source: np.ndarray, target: np.ndarray) -> dfc.Registration:
    return dfc.register(source, target, preset="indoor")
