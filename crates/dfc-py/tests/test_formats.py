"""Issue 17, formats: the readers of PCD binary_compressed, KITTI .bin and LAS/LAZ on files written
by the tools that define them (tests/data/formats/README.md), and write_cloud by extension."""

from __future__ import annotations

import numpy as np
import pytest

import dfc
from conftest import REPO, TARGET_PLY

FORMATS = REPO / "tests" / "data" / "formats"


def test_open3d_compressed_pcd_is_the_demo_cloud():
    cloud = dfc.read_cloud(FORMATS / "open3d_compressed.pcd")
    assert cloud.dtype == np.float32
    np.testing.assert_array_equal(cloud, dfc.read_cloud(TARGET_PLY)[::16])
    np.testing.assert_array_equal(cloud, dfc.read_cloud(FORMATS / "open3d_ascii.pcd"))


def test_kitti_bin_is_its_float32_records():
    path = FORMATS / "kitti_000000_cut.bin"
    records = np.fromfile(path, dtype="<f4").reshape(-1, 4)
    np.testing.assert_array_equal(dfc.read_cloud(path), records[:, :3])


def test_las_and_laz_keep_survey_coordinates():
    las = dfc.read_cloud(FORMATS / "laspy_utm.las")
    assert las.dtype == np.float64 and las.shape == (1029, 3)
    np.testing.assert_array_equal(las, dfc.read_cloud(FORMATS / "laspy_utm.laz"))
    scan = np.fromfile(FORMATS / "kitti_000000_cut.bin", dtype="<f4").reshape(-1, 4)
    want = scan[::4, :3].astype(np.float64) + [455000.0, 5430000.0, 250.0]
    # Millimetres in the file; float32 alone would be off by up to 0.25 m at 5430 km.
    np.testing.assert_allclose(las, want, rtol=0, atol=0.5e-3 + 2e-5)


@pytest.mark.parametrize("ext", ["ply", "pcd"])
def test_write_cloud_by_extension(tmp_path, ext):
    pts = (np.arange(60, dtype=np.float64).reshape(20, 3) / 7) + [455000.0, 5430000.0, 0.0]
    normals = np.tile(np.array([[0.0, 0.6, 0.8]], dtype=np.float32), (20, 1))
    colors = np.arange(60, dtype=np.uint8).reshape(20, 3) * 4
    out = tmp_path / f"c.{ext}"
    dfc.write_cloud(out, pts, normals=normals, colors=colors)
    assert out.read_bytes().startswith(b"# .PCD" if ext == "pcd" else b"ply\n")
    back = dfc.read_cloud(out)
    assert back.dtype == np.float64
    np.testing.assert_allclose(back, pts, rtol=0, atol=1e-6)
    # Open3D's colours (floats 0-1) are accepted too, and give the same file.
    again = tmp_path / f"d.{ext}"
    dfc.write_cloud(again, pts, normals=normals, colors=colors / 255.0)
    assert again.read_bytes() == out.read_bytes()


def test_write_cloud_errors(tmp_path):
    pts = np.zeros((4, 3), dtype=np.float32)
    with pytest.raises(OSError, match=r"`\.xyz`.*\.ply, \.pcd.*c\.xyz"):
        dfc.write_cloud(tmp_path / "c.xyz", pts)
    assert not (tmp_path / "c.xyz").exists()
    with pytest.raises(ValueError, match="colors"):
        dfc.write_cloud(tmp_path / "c.ply", pts, colors=np.zeros((3, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="0-255"):
        dfc.write_cloud(tmp_path / "c.ply", pts, colors=np.full((4, 3), 300))
    with pytest.raises(ValueError, match="0-1"):
        dfc.write_cloud(tmp_path / "c.ply", pts, colors=np.full((4, 3), 1.5))
    with pytest.raises(ValueError, match="normals"):
        dfc.write_cloud(tmp_path / "c.pcd", pts, normals=np.zeros((2, 3)))


def test_bad_new_format_files_are_os_errors(tmp_path):
    cut = tmp_path / "cut.bin"
    cut.write_bytes((FORMATS / "kitti_000000_cut.bin").read_bytes()[:100])
    with pytest.raises(OSError, match="16-byte records.*cut.bin"):
        dfc.read_cloud(cut)
    half = tmp_path / "half.laz"
    laz = (FORMATS / "laspy_utm.laz").read_bytes()
    half.write_bytes(laz[: len(laz) // 2])
    with pytest.raises(OSError, match="cannot read LAS/LAZ.*half.laz"):
        dfc.read_cloud(half)
