"""The GIL is released while dfc works: other Python threads keep running, and registrations in
several threads overlap."""

from __future__ import annotations

import threading
import time

import numpy as np

import dfc
from conftest import ticks_during


def test_a_python_thread_keeps_running_during_a_registration(source, target):
    r, call_s, during = ticks_during(lambda: dfc.register(source, target, preset="indoor"))
    assert r.verified
    # Pure-Python counting runs at millions of ticks per second; with the GIL held for the whole
    # call the counter would be frozen (a handful of ticks at most, around the switch interval).
    assert call_s > 0.02
    assert during > 10_000, f"{during} ticks in {call_s:.3f} s"


def test_threads_sharing_one_registrar_overlap(source, target):
    registrar = dfc.Registrar(dfc.Config(preset="indoor"))
    registrar.register(source, target)  # warm up
    results: list = [None, None]

    def work(i: int) -> None:
        results[i] = registrar.register(source, target)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall_ms = (time.perf_counter() - t0) * 1e3
    a, b = results
    np.testing.assert_array_equal(a.target_from_source, b.target_from_source)
    # Each call measures its own duration inside Rust. Run one after the other (the GIL held),
    # the wall time would be at least the sum of the two; overlapping, it is well below it.
    busy_ms = a.timings["total_ms"] + b.timings["total_ms"]
    assert wall_ms < 0.85 * busy_ms, (wall_ms, busy_ms)
