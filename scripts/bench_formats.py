#!/usr/bin/env python3
"""Read time of one large cloud in each format dfc reads, and Open3D's on the same files.

``make`` writes the files into ``--out`` with whatever writers are importable (numpy for
``.npy`` and the KITTI ``.bin`` layout; open3d for PCD ascii / binary / binary_compressed; laspy
for LAS / LAZ); run it once in each environment that has them. ``time`` then reads every file
present with ``dfc.read_cloud`` and, where importable, ``open3d.io.read_point_cloud``: the
median of ``--repeat`` reads (after one warm-up read, so the file is in the page cache).

The cloud: ``3dmatch-redkitchen/cloud_bin_0.ply`` of the shared real-data folder (258342 points,
binary PLY, float x y z), copied as ``cloud.ply``.

Usage (from the repository root)::

    python scripts/bench_formats.py make --src ../shared/data/real --out bench-out/formats
    python scripts/bench_formats.py time --out bench-out/formats [--repeat 20]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import time

import numpy as np


def read_ply_xyz(path: str) -> np.ndarray:
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    count = next(int(h.split()[2]) for h in data[:end].decode().splitlines() if h.startswith("element vertex"))
    return np.frombuffer(data, dtype="<f4", count=3 * count, offset=end).reshape(count, 3)


def make(src: str, out: str) -> None:
    os.makedirs(out, exist_ok=True)
    ply = os.path.join(out, "cloud.ply")
    shutil.copyfile(os.path.join(src, "3dmatch-redkitchen", "cloud_bin_0.ply"), ply)
    pts = read_ply_xyz(ply)
    np.save(os.path.join(out, "cloud.npy"), pts)
    np.concatenate([pts, np.zeros((len(pts), 1), np.float32)], axis=1).astype("<f4").tofile(
        os.path.join(out, "cloud.bin")
    )
    made = ["ply", "npy", "bin"]
    try:
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
        o3d.io.write_point_cloud(os.path.join(out, "cloud_ascii.pcd"), cloud, write_ascii=True)
        o3d.io.write_point_cloud(os.path.join(out, "cloud_binary.pcd"), cloud)
        o3d.io.write_point_cloud(os.path.join(out, "cloud_compressed.pcd"), cloud, compressed=True)
        made += ["pcd (open3d " + o3d.__version__ + ")"]
    except ImportError:
        pass
    try:
        import laspy

        header = laspy.LasHeader(point_format=0, version="1.2")
        header.scales = np.array([0.0001, 0.0001, 0.0001])
        header.offsets = np.zeros(3)
        las = laspy.LasData(header)
        las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
        las.write(os.path.join(out, "cloud.las"))
        las.write(os.path.join(out, "cloud.laz"), laz_backend=laspy.LazBackend.Lazrs)
        made += ["las, laz (laspy " + laspy.__version__ + ")"]
    except ImportError:
        pass
    print(f"{len(pts)} points written as {', '.join(made)} into {out}")


def median_ms(read, path: str, repeat: int) -> float:
    read(path)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        read(path)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def time_reads(out: str, repeat: int) -> None:
    readers = []
    try:
        import dfc

        readers.append(("dfc", dfc.read_cloud, None))
    except ImportError:
        pass
    try:
        import open3d as o3d

        readers.append(("open3d", o3d.io.read_point_cloud, {".ply", ".pcd"}))
    except ImportError:
        pass
    names = ["cloud.ply", "cloud_binary.pcd", "cloud_compressed.pcd", "cloud_ascii.pcd", "cloud.npy", "cloud.bin", "cloud.las", "cloud.laz"]
    print("| file | bytes | " + " | ".join(f"{r[0]} ms" for r in readers) + " |")
    for name in names:
        path = os.path.join(out, name)
        if not os.path.exists(path):
            continue
        cells = []
        for _, read, exts in readers:
            ok = exts is None or os.path.splitext(name)[1] in exts
            cells.append(f"{median_ms(read, path, repeat):.1f}" if ok else "-")
        print(f"| {name} | {os.path.getsize(path)} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=["make", "time"])
    parser.add_argument("--src", default="../shared/data/real")
    parser.add_argument("--out", default="bench-out/formats")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    if args.what == "make":
        make(args.src, args.out)
    else:
        time_reads(args.out, args.repeat)


if __name__ == "__main__":
    main()
