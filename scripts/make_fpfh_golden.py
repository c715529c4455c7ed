#!/usr/bin/env python3
"""Make the FPFH golden file ``tests/data/fpfh_golden/`` with Open3D, to check dfc's FPFH against.

Steps (all deterministic):

1. read ``tests/data/demo/cloud_bin_0.ply`` and voxel-downsample it with Open3D at 0.05 m;
2. keep the points inside the axis-aligned cube of side 1.5 m centred on the per-axis median
   point, sorted lexicographically by (x, y, z);
3. round-trip those points through ``%.9g`` text, so the float64 values the later steps see are
   exactly the ones in ``input.txt``;
4. estimate normals on that subset with ``KDTreeSearchParamHybrid(radius=0.10, max_nn=30)``
   (Open3D leaves their sign as it finds it), and round-trip them through ``%.9g`` text too;
5. compute FPFH on exactly those points and normals with
   ``KDTreeSearchParamHybrid(radius=0.25, max_nn=100)``.

Writes ``input.txt`` (x y z nx ny nz per line), ``fpfh_open3d.txt`` (33 numbers per line, same
order) and ``README.md``.

Usage::

    .venv-bench/bin/python scripts/make_fpfh_golden.py [--input tests/data/demo/cloud_bin_0.ply]
                                                       [--out tests/data/fpfh_golden]
"""

from __future__ import annotations

import argparse
import io
import os
import sys

import numpy as np
import open3d as o3d

VOXEL = 0.05
CUBE = 1.5
NORMAL_RADIUS, NORMAL_MAX_NN = 0.10, 30
FPFH_RADIUS, FPFH_MAX_NN = 0.25, 100
MAX_POINTS = 2000


def text_roundtrip(a: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Format each row of ``a`` with ``%.9g`` and parse it back: (parsed float64 array, lines)."""
    lines = [" ".join("%.9g" % v for v in row) for row in a]
    parsed = np.loadtxt(io.StringIO("\n".join(lines)), dtype=np.float64, ndmin=2)
    return parsed, lines


def main() -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.normpath(os.path.join(here, ".."))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--input", default=os.path.join(root, "tests", "data", "demo", "cloud_bin_0.ply"))
    parser.add_argument("--out", default=os.path.join(root, "tests", "data", "fpfh_golden"))
    args = parser.parse_args()

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    pcd = o3d.io.read_point_cloud(args.input)
    if len(pcd.points) == 0:
        raise SystemExit(f"{args.input}: no points")
    down = pcd.voxel_down_sample(VOXEL)
    pts = np.asarray(down.points)
    centre = np.median(pts, axis=0)
    inside = np.all(np.abs(pts - centre) <= CUBE / 2, axis=1)
    sub = pts[inside]
    sub = sub[np.lexsort((sub[:, 2], sub[:, 1], sub[:, 0]))]
    if not 100 <= len(sub) <= MAX_POINTS:
        raise SystemExit(f"subset has {len(sub)} points, expected 100..{MAX_POINTS}")

    xyz, _ = text_roundtrip(sub)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS, max_nn=NORMAL_MAX_NN))
    normals, _ = text_roundtrip(np.asarray(cloud.normals))

    final = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    final.normals = o3d.utility.Vector3dVector(normals)
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        final, o3d.geometry.KDTreeSearchParamHybrid(radius=FPFH_RADIUS, max_nn=FPFH_MAX_NN))
    feat = np.asarray(fpfh.data).T  # (N, 33)
    assert feat.shape == (len(xyz), 33)

    os.makedirs(args.out, exist_ok=True)
    input_lines = [" ".join("%.9g" % v for v in np.concatenate([p, n])) for p, n in zip(xyz, normals)]
    # Formatting the parsed values again must give the same text (the round trip is stable).
    again, _ = text_roundtrip(np.hstack([xyz, normals]))
    assert np.array_equal(again, np.hstack([xyz, normals]))
    with open(os.path.join(args.out, "input.txt"), "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(input_lines) + "\n")
    with open(os.path.join(args.out, "fpfh_open3d.txt"), "w", encoding="utf-8", newline="\n") as f:
        for row in feat:
            f.write(" ".join("%.9g" % v for v in row) + "\n")

    block_sums = feat.reshape(-1, 3, 11).sum(axis=2)
    empty = int(np.sum(np.all(feat == 0, axis=1)))
    full = int(np.sum(np.all(np.abs(block_sums - 200) < 1e-4, axis=1)))
    default_normals = int(np.sum(np.all(normals == [0.0, 0.0, 1.0], axis=1)))
    # Cross-check with the independent numpy reference next to this script.
    sys.path.insert(0, here)
    from check_fpfh_golden import fpfh as reference_fpfh  # noqa: E402
    check_diff = float(np.abs(reference_fpfh(xyz, normals, FPFH_RADIUS, FPFH_MAX_NN) - feat).max())
    if check_diff > 1e-6:
        raise SystemExit(f"numpy reference FPFH differs from Open3D's by {check_diff}")
    rel_input = os.path.relpath(os.path.abspath(args.input), root)
    readme = f"""# FPFH golden file (Open3D {o3d.__version__})

For checking that dfc's FPFH equals Open3D's. Made by `scripts/make_fpfh_golden.py`:

    .venv-bench/bin/python scripts/make_fpfh_golden.py

(venv: `scripts/requirements-bench.txt`, i.e. `open3d-cpu=={o3d.__version__}` and numpy {np.__version__},
Python 3.11.)

## How it was made
1. `{rel_input}` (the demo fragment, see `tests/data/demo/README.md`) read with Open3D and
   `voxel_down_sample({VOXEL})`: {len(pts)} points.
2. Subset: the points with |p - m|_inf <= {CUBE / 2} m, where m is the per-axis median of the
   downsampled points (m = {centre[0]:.6f} {centre[1]:.6f} {centre[2]:.6f}); sorted
   lexicographically by (x, y, z). **{len(xyz)} points.**
3. Normals estimated by Open3D on that subset alone (not the full cloud), from the points as
   read back from their `%.9g` text: `estimate_normals(KDTreeSearchParamHybrid(radius={NORMAL_RADIUS}, max_nn={NORMAL_MAX_NN}))`,
   no orientation step (the signs are Open3D's arbitrary ones; FPFH depends on them, so use the
   normals as given).
4. FPFH: `o3d.pipelines.registration.compute_fpfh_feature(cloud, KDTreeSearchParamHybrid(radius={FPFH_RADIUS}, max_nn={FPFH_MAX_NN}))`.

## Files
- `input.txt`: {len(xyz)} lines, `x y z nx ny nz` (`%.9g`).
- `fpfh_open3d.txt`: {len(xyz)} lines in the same order, 33 numbers each (`%.9g`): Open3D's 3 x 11
  bins. In Open3D each 11-bin block is 100 x (the 1/d^2-weighted sum of the neighbours' SPFH,
  normalised to sum 1) plus the point's own SPFH (itself normalised to 100), so a block sums to 200
  for a point with neighbours: {full} rows have all three blocks at 200 (within 1e-4), {empty} rows are
  all zero (a point with no neighbour within {FPFH_RADIUS} m).
- {default_normals} points have normal exactly `0 0 1`: Open3D's default for a point with fewer than 3
  neighbours within {NORMAL_RADIUS} m. They are kept as they are; FPFH used them like any other normal.

**The FPFH was computed on exactly the points and normals in `input.txt`, parsed as float64 from
that text** (both were round-tripped through the text before Open3D used them). So another
implementation given the same input (as float64) and the same search (the up to {FPFH_MAX_NN} nearest
neighbours within radius {FPFH_RADIUS}) must reproduce `fpfh_open3d.txt` up to floating-point rounding;
only exact ties in neighbour distance at the max_nn cut or at the radius could legitimately differ.
Comparing the normals too: recomputing them from the xyz columns with radius {NORMAL_RADIUS} / {NORMAL_MAX_NN}
neighbours should give the same normals up to sign.

`scripts/check_fpfh_golden.py` (numpy only) is an independent re-implementation of Open3D's formula
that recomputes `fpfh_open3d.txt` from `input.txt`; it documents the exact binning and weighting
(neighbours: nearest first, the point itself skipped; SPFH over the other neighbours; FPFH = block-
normalised 1/d^2-weighted neighbour SPFH x 100 + own SPFH). Its max abs difference here: {check_diff:.2g}.
"""
    with open(os.path.join(args.out, "README.md"), "w", encoding="utf-8", newline="\n") as f:
        f.write(readme)
    print(f"{len(pts)} downsampled points, {len(xyz)} in the subset; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
