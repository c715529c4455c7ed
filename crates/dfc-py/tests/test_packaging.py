"""What the installed wheel is and carries besides the module: its distribution name, tag and
extras, and both license texts."""

from __future__ import annotations

import importlib.metadata
import platform

from conftest import REPO

DIST = "dfc-registration"


def test_the_wheel_ships_both_license_texts():
    dist = importlib.metadata.distribution(DIST)
    assert dist.metadata["License-Expression"] == "MIT OR Apache-2.0"
    assert sorted(dist.metadata.get_all("License-File") or []) == ["LICENSE-APACHE", "LICENSE-MIT"]
    for name in ("LICENSE-MIT", "LICENSE-APACHE"):
        shipped = dist.read_text(f"licenses/{name}")
        assert shipped == (REPO / name).read_text(), name
    assert "Copyright (c) the dfc authors" in dist.read_text("licenses/LICENSE-MIT")
    assert "Apache License\n                        Version 2.0" in dist.read_text("licenses/LICENSE-APACHE")


def test_the_wheel_is_abi3_manylinux2014():
    wheel = importlib.metadata.distribution(DIST).read_text("WHEEL") or ""
    tags = {line.split(":", 1)[1].strip() for line in wheel.splitlines() if line.startswith("Tag:")}
    machine = platform.machine()
    assert tags == {f"cp39-abi3-manylinux_2_17_{machine}", f"cp39-abi3-manylinux2014_{machine}"}, wheel
    assert "Root-Is-Purelib: false" in wheel


def test_onnxruntime_is_the_learned_extra_at_the_version_ort_accepts():
    meta = importlib.metadata.distribution(DIST).metadata
    assert meta.get_all("Provides-Extra") == ["learned"]
    requires = sorted(meta.get_all("Requires-Dist") or [])
    assert requires == ["numpy>=1.21", "onnxruntime>=1.31 ; extra == 'learned'"], requires
