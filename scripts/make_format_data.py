#!/usr/bin/env python3
"""Make the small reader-test files in ``tests/data/formats/``, each written by the tool that
defines its format.

Three parts, each run on its own (they need different packages):

``pcd`` (needs open3d, e.g. ``pip install open3d-cpu==0.20.0``)
    Every 16th point of ``tests/data/demo/cloud_bin_0.ply``, normals estimated by Open3D
    (hybrid search, radius 0.1 m, 30 neighbours), colour of point ``i`` (its index in the
    subsample) ``(7 i mod 256, 13 i mod 256, 29 i mod 256) / 255``, written by
    ``open3d.io.write_point_cloud`` twice: ``open3d_compressed.pcd`` (``compressed=True``,
    ``DATA binary_compressed``) and ``open3d_ascii.pcd`` (``write_ascii=True``).

``kitti`` (numpy only)
    ``kitti_000000_cut.bin``: every 30th point of the KITTI odometry velodyne scan
    ``kitti/000000.ply`` of the shared real-data folder (sequence 00, scan 0; x y z only) as the
    velodyne ``.bin`` layout, float32 ``x y z intensity`` little-endian. The shared PLY has no
    reflectance, so the intensity column is made up: ``min(range / 100 m, 1)``.

``las`` (needs ``laspy[lazrs]``)
    Every 4th point of ``kitti_000000_cut.bin``, moved to survey-scale coordinates (plus
    ``(455000, 5430000, 250)`` m, UTM-like), written by laspy as LAS 1.2 point format 2 with
    scale 0.001 m and offset ``(455000, 5430000, 0)``: ``laspy_utm.las`` and (lazrs backend)
    ``laspy_utm.laz``. Colour of point ``i``: ``(7 i mod 256, 13 i mod 256, 29 i mod 256) * 257``
    (16-bit), intensity ``i``.

Usage (from the repository root)::

    python scripts/make_format_data.py pcd   [--out tests/data/formats]
    python3 scripts/make_format_data.py kitti --src ../shared/data/real [--out tests/data/formats]
    python scripts/make_format_data.py las   [--out tests/data/formats]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

SURVEY_SHIFT_M = np.array([455000.0, 5430000.0, 250.0])


def read_ply_xyz(path: str) -> np.ndarray:
    """The x y z float columns of a binary little-endian PLY with only those properties."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header or header.count("property float x") != 1:
        raise SystemExit(f"expected a binary little-endian PLY of float x y z: {path}")
    count = next(int(h.split()[2]) for h in header if h.startswith("element vertex"))
    return np.frombuffer(data, dtype="<f4", count=3 * count, offset=end).reshape(count, 3)


def test_colours(n: int) -> np.ndarray:
    i = np.arange(n)
    return np.stack([(7 * i) % 256, (13 * i) % 256, (29 * i) % 256], axis=1)


def make_pcd(out: str) -> None:
    import open3d as o3d

    pts = read_ply_xyz("tests/data/demo/cloud_bin_0.ply")[::16].astype(np.float64)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=30))
    cloud.colors = o3d.utility.Vector3dVector(test_colours(len(pts)) / 255.0)
    o3d.io.write_point_cloud(os.path.join(out, "open3d_compressed.pcd"), cloud, compressed=True)
    o3d.io.write_point_cloud(os.path.join(out, "open3d_ascii.pcd"), cloud, write_ascii=True)
    print(f"pcd: {len(pts)} points, open3d {o3d.__version__}")


def make_kitti(src: str, out: str) -> None:
    pts = read_ply_xyz(os.path.join(src, "kitti", "000000.ply"))[::30].astype(np.float32)
    intensity = np.minimum(np.linalg.norm(pts, axis=1) / 100.0, 1.0).astype(np.float32)
    scan = np.concatenate([pts, intensity[:, None]], axis=1).astype("<f4")
    scan.tofile(os.path.join(out, "kitti_000000_cut.bin"))
    print(f"kitti: {len(scan)} points; first {scan[0].tolist()}, last {scan[-1].tolist()}")


def make_las(out: str) -> None:
    import laspy

    scan = np.fromfile(os.path.join(out, "kitti_000000_cut.bin"), dtype="<f4").reshape(-1, 4)
    xyz = scan[::4, :3].astype(np.float64) + SURVEY_SHIFT_M
    header = laspy.LasHeader(point_format=2, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([455000.0, 5430000.0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rgb = test_colours(len(xyz)) * 257
    las.red, las.green, las.blue = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    las.intensity = np.arange(len(xyz))
    las.write(os.path.join(out, "laspy_utm.las"))
    las.write(os.path.join(out, "laspy_utm.laz"), laz_backend=laspy.LazBackend.Lazrs)
    print(f"las: {len(xyz)} points, laspy {laspy.__version__}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=["pcd", "kitti", "las"])
    parser.add_argument("--src", default="../shared/data/real", help="the shared real-data folder (kitti)")
    parser.add_argument("--out", default="tests/data/formats")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    if args.part == "pcd":
        make_pcd(args.out)
    elif args.part == "kitti":
        make_kitti(args.src, args.out)
    else:
        make_las(args.out)


if __name__ == "__main__":
    main()
