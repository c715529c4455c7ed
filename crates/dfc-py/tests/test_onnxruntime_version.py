"""An onnxruntime package older than the binding accepts (1.31) is named with the command that
upgrades it, before any library is loaded; the `learned` extra's floor is that version, so
`pip install "dfc-registration[learned]"` upgrades it at install time."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

import dfc

pytest.importorskip("onnxruntime", reason="the check reads the installed onnxruntime package")

POINTS = np.random.default_rng(0).random((200, 3))


@pytest.fixture()
def onnxruntime_1_22(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "1.22.0" if name == "onnxruntime" else real(name))
    monkeypatch.delenv("ORT_DYLIB_PATH", raising=False)


@pytest.mark.parametrize("call", [
    lambda: dfc.register(POINTS, POINTS, method="dfc"),
    lambda: dfc.Registrar(dfc.Config(method="dfc")),
    lambda: dfc.register_correspondences(POINTS, POINTS, inlier_threshold_m=0.1, method="dfc"),
])
def test_an_old_onnxruntime_is_named_with_the_upgrade_command(onnxruntime_1_22, call):
    with pytest.raises(dfc.OnnxRuntimeError, match=r"needs onnxruntime 1\.31 or later, but onnxruntime 1\.22\.0 is installed; `pip install \"dfc-registration\[learned\]\"`"):
        call()


def test_other_methods_do_not_look_at_onnxruntime(onnxruntime_1_22):
    assert dfc.register_correspondences(POINTS, POINTS, inlier_threshold_m=0.1).method == "sc2"


def test_the_installed_onnxruntime_is_recent_enough():
    major, minor = (int(x) for x in importlib.metadata.version("onnxruntime").split(".")[:2])
    assert (major, minor) >= (1, 31)
