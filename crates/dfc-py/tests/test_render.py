"""dfc.render: the picture of `dfc register --render` (its bytes, when given the same
registration), its size from the PNG header, the file written, and bad input."""

from __future__ import annotations

import struct
import subprocess

import numpy as np
import pytest

import dfc
from conftest import DEMO, SOURCE_PLY, TARGET_PLY, dfc_cli

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(png: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's header (its first chunk, IHDR)."""
    assert png[:8] == PNG_SIGNATURE
    length, kind = struct.unpack(">I4s", png[8:16])
    assert kind == b"IHDR" and length == 13
    return struct.unpack(">II", png[16:24])


def test_render_a_registration_returns_png_bytes_of_the_documented_size(source, target, indoor):
    png = dfc.render(source, target, indoor)
    assert isinstance(png, bytes)
    assert png_size(png) == (1256, 936)  # the size of RenderOptions' defaults
    assert png.endswith(b"\x00\x00\x00\x00IEND\xaeB`\x82"), "the last chunk is IEND"
    assert dfc.render(source, target, indoor) == png, "deterministic"
    # panel_px sets the size: 3 panels + 2 gaps + 2 margins wide.
    small = dfc.render(source, target, indoor.target_from_source, panel_px=120)
    assert png_size(small) == (3 * 120 + 2 * 16 + 2 * 12, png_size(png)[1] - 2 * (400 - 120))


def test_the_same_bytes_as_the_cli(tmp_path, source, target):
    exe = dfc_cli()
    if exe is None or not exe.exists():
        pytest.skip("the dfc CLI is not built: run `cargo build --release -p dfc-cli` or set DFC_CLI")
    out = tmp_path / "cli.png"
    done = subprocess.run(
        [str(exe), "register", str(SOURCE_PLY), str(TARGET_PLY), "--preset", "indoor", "--render", str(out)],
        capture_output=True, text=True, check=False,
    )
    assert done.returncode == 0, done.stderr
    r = dfc.register(source, target, preset="indoor")
    # Paths give the title the CLI writes (the files' names and the result).
    assert dfc.render(SOURCE_PLY, TARGET_PLY, r) == out.read_bytes()
    mine = tmp_path / "mine.png"
    assert dfc.render(str(SOURCE_PLY), str(TARGET_PLY), r, mine) is None
    assert mine.read_bytes() == out.read_bytes()


def test_transforms_refinements_lines_and_titles_change_the_picture(source, target, gt, indoor):
    plain = dfc.render(source, target)
    assert png_size(plain) == (1256, 936)
    aligned = dfc.render(source, target, gt)
    assert aligned != plain
    refined = dfc.refine(source, target, gt, threshold_m=0.05)
    assert dfc.render(source, target, refined) == dfc.render(source, target, refined.target_from_source)
    # A Registration draws its inlier correspondences; given lines replace them.
    src, tgt = indoor.correspondences
    mask = indoor.inlier_mask
    with_lines = dfc.render(source, target, indoor.target_from_source, lines=(src[mask], tgt[mask]))
    assert with_lines != dfc.render(source, target, indoor.target_from_source)
    assert dfc.render(source, target, gt, title="a title") != aligned


def test_far_from_zero_clouds_render_as_near_zero(source, target, gt):
    by = np.array([500_000.0, 5_000_000.0, 100.0])
    shift = np.eye(4)
    shift[:3, 3] = by
    far = dfc.render(source.astype(np.float64) + by, target.astype(np.float64) + by,
                     shift @ gt @ np.linalg.inv(shift))
    assert png_size(far) == (1256, 936)


@pytest.mark.parametrize(
    "kwargs, expect",
    [
        ({"panel_px": 10}, "the panel size must be 64 to 4096 pixels, got 10"),
        ({"panel_px": -1}, "`panel_px` must be a number >= 0, got -1"),
        ({"point_radius_px": 17}, "the point radius must be at most 16 pixels"),
        ({"max_lines": -1}, "`max_lines` must be a number >= 0"),
        ({"transform": np.eye(3)}, r"`transform` must be a 4x4 rigid transform"),
        ({"transform": np.diag([2.0, 2.0, 2.0, 1.0])}, r"`transform` is not a rigid transform"),
        ({"lines": np.zeros((4, 3))}, r"`lines` must be a \(source_points, target_points\) pair"),
        ({"lines": (np.zeros((4, 3)), np.zeros((5, 3)))}, "got 4 and 5"),
        ({"lines": (np.zeros((4, 2)), np.zeros((4, 3)))}, r"`lines\[0\]` must be an \(N, 3\) array"),
        ({"threads": 0}, "`threads` must be at least 1"),
    ],
)
def test_bad_options_raise_value_error(source, target, kwargs, expect):
    with pytest.raises(ValueError, match=expect):
        dfc.render(source, target, **kwargs)


def test_bad_clouds_and_paths(tmp_path, source, target):
    with pytest.raises(ValueError, match=r"`target` must be an \(N, 3\) array of floats"):
        dfc.render(source, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="no points: source"):
        dfc.render(np.zeros((0, 3)), target)
    jpg = tmp_path / "result.jpg"
    with pytest.raises(OSError, match=r"ending in \.png: .*result\.jpg"):
        dfc.render(source, target, None, jpg)
    assert not jpg.exists()
    with pytest.raises(FileNotFoundError):
        dfc.render(source, target, None, tmp_path / "no" / "such" / "folder" / "result.png")
    with pytest.raises(FileNotFoundError):
        dfc.render(DEMO / "missing.ply", target)
