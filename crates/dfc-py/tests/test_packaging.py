"""What the installed wheel carries besides the module: both license texts."""

from __future__ import annotations

import importlib.metadata

from conftest import REPO


def test_the_wheel_ships_both_license_texts():
    dist = importlib.metadata.distribution("dfc")
    assert dist.metadata["License-Expression"] == "MIT OR Apache-2.0"
    assert sorted(dist.metadata.get_all("License-File") or []) == ["LICENSE-APACHE", "LICENSE-MIT"]
    for name in ("LICENSE-MIT", "LICENSE-APACHE"):
        shipped = dist.read_text(f"licenses/{name}")
        assert shipped == (REPO / name).read_text(), name
    assert "Copyright (c) the dfc authors" in dist.read_text("licenses/LICENSE-MIT")
    assert "Apache License\n                        Version 2.0" in dist.read_text("licenses/LICENSE-APACHE")
