"""The examples of the repository's examples/ folder run and register the demo pair."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest

from conftest import REPO


@pytest.mark.skipif(importlib.util.find_spec("open3d") is None, reason="open3d is not installed (pip install open3d)")
def test_open3d_interop_example_registers_the_demo_pair():
    # In a child process: open3d stays out of this one.
    out = subprocess.run(
        [sys.executable, str(REPO / "examples" / "open3d_interop.py")], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stdout + out.stderr
    errors = re.findall(r"verified=True inliers=\d+/\d+ re_deg=([\d.]+) te_m=([\d.]+)", out.stdout)
    assert len(errors) == 2, out.stdout
    for re_deg, te_m in errors:
        assert float(re_deg) < 5.0 and float(te_m) < 0.3, out.stdout
    fitness = re.search(r"open3d evaluate_registration: fitness=([\d.]+)", out.stdout)
    assert fitness and float(fitness.group(1)) > 0.3, out.stdout
