"""dfc works in a child created by fork() after the parent has used it (multiprocessing's fork
start method, ProcessPoolExecutor on Linux, PyTorch DataLoader workers): the thread pools are
built per process, so a child never waits on the parent's worker threads, which it does not have.
"""

from __future__ import annotations

import multiprocessing
import os
import sys

import numpy as np
import pytest

import dfc
from conftest import SOURCE_PLY, TARGET_PLY

# Long enough for a registration on a slow machine; a child that hangs fails the test instead of
# blocking the suite.
TIMEOUT_S = 120

pytestmark = [
    pytest.mark.skipif(
        sys.platform == "win32" or "fork" not in multiprocessing.get_all_start_methods(),
        reason="no fork on this platform",
    ),
    # Python 3.12+ warns that forking a process with threads (here: dfc's idle worker threads)
    # may deadlock; avoiding that deadlock is what this test checks.
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]


def _register_in_child(_: int) -> tuple[int, np.ndarray, int, int]:
    """Reads and registers the demo pair in the child; also runs a stage function."""
    source = dfc.read_ply(SOURCE_PLY)
    target = dfc.read_ply(TARGET_PLY)
    r = dfc.register(source, target, preset="indoor")
    down = dfc.voxel_down(source, 0.05)
    return os.getpid(), r.target_from_source, r.num_inliers, len(down)


def test_two_forked_children_register_after_the_parent_did(source, target):
    parent = dfc.register(source, target, preset="indoor")
    parent_down = dfc.voxel_down(source, 0.05)
    with multiprocessing.get_context("fork").Pool(2) as pool:
        results = pool.map_async(_register_in_child, range(2)).get(timeout=TIMEOUT_S)
    assert len(results) == 2
    for pid, target_from_source, num_inliers, num_down in results:
        assert pid != os.getpid()
        np.testing.assert_array_equal(target_from_source, parent.target_from_source)
        assert num_inliers == parent.num_inliers
        assert num_down == len(parent_down)


def test_a_child_of_a_child_registers(source, target):
    # A fork of a process that was itself forked after using dfc: the pools are rebuilt again.
    parent = dfc.register(source, target, preset="indoor")
    ctx = multiprocessing.get_context("fork")
    queue = ctx.SimpleQueue()
    _join(ctx.Process(target=_register_then_fork, args=(queue,)))
    child, grandchild = queue.get(), queue.get()
    for target_from_source in (child, grandchild):
        np.testing.assert_array_equal(target_from_source, parent.target_from_source)


def _register_then_fork(queue) -> None:
    queue.put(_register_in_child(0)[1])
    ctx = multiprocessing.get_context("fork")
    _join(ctx.Process(target=lambda: queue.put(_register_in_child(0)[1])))


def _join(process) -> None:
    """Starts `process` and waits for it; a process that hangs is killed and fails the test."""
    process.start()
    process.join(TIMEOUT_S)
    if process.is_alive():
        process.kill()
        raise TimeoutError(f"the forked process {process.pid} did not finish in {TIMEOUT_S} s")
    assert process.exitcode == 0, process.exitcode
