#!/usr/bin/env python3
"""Make tests/data/multiway/redkitchen4: four 3DMatch redkitchen fragments, downsampled, with poses.

Reads ``SRC/redkitchen4/sequence.tsv`` of the shared multiway folder (fragments 0, 1, 4 and 10 of
7-scenes-redkitchen, poses chained from the official gt.log, fragment 0 the world frame),
downsamples each cloud with the same centroid-per-voxel grid as ``scripts/make_demo_data.py``
and writes the PLYs and a ``sequence.tsv`` pointing at them (poses copied as written); fragments
identical to the demo pair's (0 and 1) are not copied, the sequence points at ``tests/data/demo``.
Rerunning gives byte-identical files.

Usage::

    python3 scripts/make_multiway_data.py [--src ../shared/data/multiway] [--out tests/data/multiway] [--voxel 0.025]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_demo_data import read_ply_xyz, voxel_downsample, write_ply_xyz  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    parser.add_argument("--src", default=os.path.join(here, "..", "..", "shared", "data", "multiway"),
                        help="shared multiway folder (default: ../shared/data/multiway, next to the repository root)")
    parser.add_argument("--out", default=os.path.join(here, "..", "tests", "data", "multiway"),
                        help="output folder (default: tests/data/multiway)")
    parser.add_argument("--voxel", type=float, default=0.025, help="voxel size in metres")
    args = parser.parse_args()

    seq = os.path.join(args.src, "redkitchen4", "sequence.tsv")
    out = os.path.join(args.out, "redkitchen4")
    os.makedirs(out, exist_ok=True)
    with open(seq, encoding="utf-8") as f:
        header = f.readline().rstrip("\n")
        rows = [line.rstrip("\n").split("\t") for line in f if line.strip()]
    lines = [header]
    for name, cloud, pose in rows:
        pts = read_ply_xyz(os.path.join(os.path.dirname(seq), cloud))
        down = voxel_downsample(pts, args.voxel)
        dst = os.path.join(out, f"{name}.ply")
        write_ply_xyz(dst, down)
        size = os.path.getsize(dst)
        # Fragments 0 and 1 are the demo pair's clouds, byte for byte: point there instead.
        demo = os.path.join(args.out, "..", "demo", f"{name}.ply")
        rel = f"{name}.ply"
        if os.path.exists(demo) and open(demo, "rb").read() == open(dst, "rb").read():
            os.remove(dst)
            rel = f"../../demo/{name}.ply"
        print(f"{name}: {len(pts)} -> {len(down)} points, {size} bytes -> {rel}")
        lines.append("\t".join([name, rel, pose]))
    with open(os.path.join(out, "sequence.tsv"), "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
