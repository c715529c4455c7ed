#!/usr/bin/env python3
"""Make the small demo pair in ``tests/data/demo/`` from the 3DMatch redkitchen fragments.

Reads ``cloud_bin_0.ply`` and ``cloud_bin_1.ply`` (binary PLY, x y z float) from the shared
real-data folder, voxel-downsamples each with a centroid-per-voxel grid, and writes:

- ``cloud_bin_0.ply``, ``cloud_bin_1.ply``: binary little-endian PLY, ``float x, float y, float z``
- ``pairs.tsv``: the ``dfc eval`` manifest with the single pair ``redkitchen_0_1``
  (source = cloud_bin_1, target = cloud_bin_0), ground truth copied from the shared manifest
- ``gt.txt``: that 4x4 ground-truth matrix (p_target = T * p_source), 4 lines of 4 numbers

Only numpy is needed, so anyone can rerun it.  The voxel grid is deterministic: a point p falls in
voxel ``floor(p / voxel)`` (computed in float64), each voxel's output point is the mean of its
points (float64, then stored as float32), and voxels are written in lexicographic order of their
integer key (kx, ky, kz).

Usage::

    python3 scripts/make_demo_data.py [--src ../shared/data/real] [--out tests/data/demo]
                                      [--voxel 0.025]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

PLY_TYPES = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}

PAIR_NAME = "redkitchen_0_1"
MANIFEST_HEADER = [
    "name", "dataset", "source", "target", "re_max_deg", "te_max_m", "voxel_m",
    "target_from_source",
]


def read_ply_xyz(path: str) -> np.ndarray:
    """Read the x, y, z properties of the ``vertex`` element of a binary PLY as an (N, 3) float64 array.

    Supports ``binary_little_endian`` and ``binary_big_endian`` files whose vertex element has
    only scalar properties (any types), and ``vertex`` as the first element.
    """
    with open(path, "rb") as f:
        first = f.readline().strip()
        if first != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        fmt = None
        elements: list[tuple[str, int, list[tuple[str, str]]]] = []
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: no end_header")
            words = line.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                if words[1] == "list":
                    raise ValueError(f"{path}: list property in element {elements[-1][0]!r} not supported")
                elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
            elif words[0] == "end_header":
                break
        if fmt == "binary_little_endian":
            endian = "<"
        elif fmt == "binary_big_endian":
            endian = ">"
        else:
            raise ValueError(f"{path}: format {fmt!r} not supported (binary only)")
        if not elements or elements[0][0] != "vertex":
            raise ValueError(f"{path}: first element must be 'vertex'")
        _, count, props = elements[0]
        dtype = np.dtype([(name, endian + code) for name, code in props])
        data = np.fromfile(f, dtype=dtype, count=count)
    if len(data) != count:
        raise ValueError(f"{path}: expected {count} vertices, read {len(data)}")
    return np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)


def write_ply_xyz(path: str, points: np.ndarray) -> None:
    """Write an (N, 3) array as a binary little-endian PLY with ``float x, float y, float z``."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    header = (
        "ply\n"
        "format binary_little_endian 1.0\n"
        f"element vertex {len(pts)}\n"
        "property float x\n"
        "property float y\n"
        "property float z\n"
        "end_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(pts.tobytes())


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroid-per-voxel downsampling, voxels in lexicographic order of their integer key."""
    keys = np.floor(points / voxel).astype(np.int64)
    # np.unique(axis=0) sorts rows lexicographically (kx, then ky, then kz).
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3), dtype=np.float64)
    for d in range(3):
        sums[:, d] = np.bincount(inverse, weights=points[:, d], minlength=len(counts))
    return sums / counts[:, None]


def read_ground_truth(manifest: str, name: str) -> list[str]:
    """Return the 16 ground-truth numbers (as written) of pair ``name`` in a pairs.tsv manifest."""
    with open(manifest, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split("\t")
        col = {c: i for i, c in enumerate(header)}
        for line in f:
            fields = line.rstrip("\n").split("\t")
            if fields and fields[col["name"]] == name:
                numbers = fields[col["target_from_source"]].split()
                if len(numbers) != 16:
                    raise ValueError(f"{manifest}: {name}: expected 16 numbers, got {len(numbers)}")
                return numbers
    raise KeyError(f"{manifest}: no pair named {name!r}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    parser.add_argument("--src", default=os.path.join(here, "..", "..", "shared", "data", "real"),
                        help="shared real-data folder holding pairs.tsv and 3dmatch-redkitchen/ "
                        "(default: ../shared/data/real, next to the repository root)")
    parser.add_argument("--out", default=os.path.join(here, "..", "tests", "data", "demo"),
                        help="output folder (default: tests/data/demo)")
    parser.add_argument("--voxel", type=float, default=0.025, help="voxel size in metres")
    args = parser.parse_args()

    os.makedirs(args.out, exist_ok=True)
    for name in ("cloud_bin_0.ply", "cloud_bin_1.ply"):
        src = os.path.join(args.src, "3dmatch-redkitchen", name)
        pts = read_ply_xyz(src)
        down = voxel_downsample(pts, args.voxel)
        dst = os.path.join(args.out, name)
        write_ply_xyz(dst, down)
        print(f"{name}: {len(pts)} -> {len(down)} points, {os.path.getsize(dst)} bytes")

    gt = read_ground_truth(os.path.join(args.src, "pairs.tsv"), PAIR_NAME)
    row = [PAIR_NAME, "3dmatch", "cloud_bin_1.ply", "cloud_bin_0.ply", "15", "0.3", "0.05", " ".join(gt)]
    with open(os.path.join(args.out, "pairs.tsv"), "w", encoding="utf-8", newline="\n") as f:
        f.write("\t".join(MANIFEST_HEADER) + "\n")
        f.write("\t".join(row) + "\n")
    with open(os.path.join(args.out, "gt.txt"), "w", encoding="utf-8", newline="\n") as f:
        for r in range(4):
            f.write(" ".join(gt[4 * r:4 * r + 4]) + "\n")
    print(f"pairs.tsv, gt.txt: {PAIR_NAME}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
