#!/usr/bin/env python3
"""Whole-process ``dfc register`` against Open3D's FPFH + RANSAC-100k, alternating, in one run.

What a user pays: for every selected pair of a ``pairs.tsv`` manifest, each round times

1. ``dfc register SOURCE TARGET --json --voxel-size-m V`` as a subprocess (its default method,
   process start, ONNX Runtime search, PLY load and ICP included), wall clock;
2. Open3D in this process: load both clouds, ``voxel_down_sample(V)``, normals
   (``KDTreeSearchParamHybrid(2V, 30)``), FPFH (``KDTreeSearchParamHybrid(5V, 100)``) and
   ``registration_ransac_based_on_feature_matching`` with ``RANSACConvergenceCriteria(100000,
   0.999)`` (the settings of ``scripts/compare_open3d.py``), no ICP;

then the other way round in the next round (so neither always runs on a warm cache). Prints per
pair the median of each and the ratio Open3D / dfc, then per dataset the median of the per-pair
ratios (how many times faster dfc is) and whether each pose is within the manifest's RE/TE limits.

Usage::

    .venv-bench/bin/python scripts/bench_register.py ../shared/data/real/pairs.tsv \\
        --dfc target/release/dfc [--datasets 3dmatch,kitti] [--rounds 5] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_open3d import pose_errors, read_manifest  # noqa: E402


def time_dfc(binary: str, p, threads: int) -> tuple[float, dict]:
    cmd = [binary, "--threads", str(threads), "--json", "register", p.source, p.target,
           "--voxel-size-m", str(p.voxel_m)]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if out.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} exited {out.returncode}: {out.stderr.strip()}")
    record = next(json.loads(line) for line in out.stdout.splitlines() if line.startswith("{"))
    return wall, record["data"]


def time_open3d(o3d, p) -> tuple[float, object]:
    import numpy as np

    reg = o3d.pipelines.registration
    v = p.voxel_m
    t0 = time.perf_counter()
    downs, feats = [], []
    for path in (p.source, p.target):
        down = o3d.io.read_point_cloud(path).voxel_down_sample(v)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
        feats.append(reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100)))
        downs.append(down)
    dist = 1.5 * v
    res = reg.registration_ransac_based_on_feature_matching(
        downs[0], downs[1], feats[0], feats[1], False, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    return time.perf_counter() - t0, np.asarray(res.transformation)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("manifest")
    ap.add_argument("--dfc", required=True, help="the dfc binary")
    ap.add_argument("--datasets", default="3dmatch,kitti", help="comma-separated dataset column values")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2, help="threads for both tools")
    ap.add_argument("--seed", type=int, default=0, help="Open3D's random seed")
    args = ap.parse_args()
    import numpy as np
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    os.environ["OMP_NUM_THREADS"] = str(args.threads)
    wanted = set(args.datasets.split(","))
    pairs = [p for p in read_manifest(args.manifest) if p.dataset in wanted]
    if not pairs:
        print(f"no pairs of datasets {sorted(wanted)} in {args.manifest}", file=sys.stderr)
        return 2
    ratios: dict[str, list[float]] = {}
    ok: dict[str, list[tuple[bool, bool]]] = {}
    print("| pair | dfc median (s) | Open3D median (s) | Open3D / dfc | dfc within limits | Open3D within limits |")
    print("|---|---|---|---|---|---|")
    for p in pairs:
        dfc_t, o3d_t = [], []
        dfc_pose = o3d_pose = None
        for r in range(args.rounds):
            o3d.utility.random.seed(args.seed)
            order = ("dfc", "o3d") if r % 2 == 0 else ("o3d", "dfc")
            for who in order:
                if who == "dfc":
                    t, data = time_dfc(args.dfc, p, args.threads)
                    dfc_t.append(t)
                    dfc_pose = np.array(data["target_from_source"], dtype=float).reshape(4, 4)
                else:
                    t, o3d_pose = time_open3d(o3d, p)
                    o3d_t.append(t)
        md, mo = statistics.median(dfc_t), statistics.median(o3d_t)
        good = []
        for pose in (dfc_pose, o3d_pose):
            re, te = pose_errors(pose, p.gt)
            good.append(re < p.re_max_deg and te < p.te_max_m)
        ratios.setdefault(p.dataset, []).append(mo / md)
        ok.setdefault(p.dataset, []).append((good[0], good[1]))
        print(f"| {p.name} | {md:.3f} | {mo:.3f} | {mo / md:.2f} | {good[0]} | {good[1]} |", flush=True)
    print()
    for dataset, rs in ratios.items():
        n_dfc = sum(g[0] for g in ok[dataset])
        n_o3d = sum(g[1] for g in ok[dataset])
        print(f"{dataset}: median Open3D / dfc = {statistics.median(rs):.2f} over {len(rs)} pairs "
              f"({args.rounds} rounds each); within limits: dfc {n_dfc}/{len(rs)}, Open3D {n_o3d}/{len(rs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
