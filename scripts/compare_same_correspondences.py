#!/usr/bin/env python3
"""Open3D RANSAC and dfc's solvers on the *same* correspondences, in one run.

For every pair of a ``pairs.tsv`` manifest: Open3D loads both clouds, voxel-downsamples them at the
row's ``voxel_m``, estimates normals (radius 2v, 30 neighbours) and FPFH (radius 5v, 100), and
matches a seeded uniform sample of at most 5000 source points to their nearest target descriptor
(Open3D's KDTreeFlann). Those correspondences go to

* Open3D ``registration_ransac_based_on_correspondence`` (100k iterations, confidence 0.999,
  distance 1.5 voxels, edge-length checker 0.9: Open3D's standard settings), timed in-process;
* ``dfc solve`` (each method given), whose solver time is taken from its ``--json`` output
  (in-process: the .npy load and process start are excluded, as Open3D's loading is).

Prints recall, median solver time and the median time ratio Open3D / dfc per dataset.

    .venv-bench/bin/python scripts/compare_same_correspondences.py ../shared/data/real/pairs.tsv \
        --dfc target/release/dfc
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_open3d import pose_errors, read_manifest  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("manifest")
    ap.add_argument("--dfc", required=True, metavar="BINARY")
    ap.add_argument("--methods", default="geometric,ransac")
    ap.add_argument("--max-correspondences", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    o3d.utility.random.seed(args.seed)
    methods = [m for m in args.methods.split(",") if m]
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for pair in read_manifest(args.manifest):
            v = pair.voxel_m
            clouds = []
            for path in (pair.source, pair.target):
                pcd = o3d.io.read_point_cloud(path).voxel_down_sample(v)
                pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
                f = o3d.pipelines.registration.compute_fpfh_feature(
                    pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100))
                clouds.append((pcd, f))
            (src, sf), (tgt, tf) = clouds
            rng = np.random.default_rng(args.seed)
            n_src = len(src.points)
            chosen = np.sort(rng.choice(n_src, min(n_src, args.max_correspondences), replace=False))
            tree = o3d.geometry.KDTreeFlann(tf)
            sfd = np.asarray(sf.data)
            nn = np.array([tree.search_knn_vector_xd(sfd[:, i], 1)[1][0] for i in chosen])
            corres = np.stack([chosen, nn], axis=1).astype(np.int32)
            sp, tp = np.asarray(src.points), np.asarray(tgt.points)

            t0 = time.perf_counter()
            res = o3d.pipelines.registration.registration_ransac_based_on_correspondence(
                src, tgt, o3d.utility.Vector2iVector(corres), 1.5 * v,
                o3d.pipelines.registration.TransformationEstimationPointToPoint(False), 3,
                [o3d.pipelines.registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                 o3d.pipelines.registration.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
                o3d.pipelines.registration.RANSACConvergenceCriteria(100000, 0.999))
            o3d_s = time.perf_counter() - t0
            re, te = pose_errors(np.asarray(res.transformation), pair.gt)
            ok = re < pair.re_max_deg and te < pair.te_max_m
            rows.append({"pair": pair.name, "dataset": pair.dataset, "method": "open3d-ransac-100k",
                         "success": ok, "time_s": o3d_s, "n": len(corres)})

            npy = os.path.join(tmp, "corr.npy")
            np.save(npy, np.concatenate([sp[chosen], tp[nn]], axis=1).astype(np.float32))
            gt = os.path.join(tmp, "gt.txt")
            np.savetxt(gt, pair.gt)
            for m in methods:
                out = subprocess.run([args.dfc, "solve", npy, "--inlier-threshold-m", str(2 * v),
                                      "--method", m, "--gt", gt, "--json", "--seed", str(args.seed)],
                                     capture_output=True, text=True, check=False)
                d = json.loads(out.stdout)["data"]
                ok = d["gt"]["re_deg"] < pair.re_max_deg and d["gt"]["te_m"] < pair.te_max_m
                rows.append({"pair": pair.name, "dataset": pair.dataset, "method": f"dfc-{m}",
                             "success": ok, "time_s": d["timings_ms"]["solver"] / 1e3, "n": len(corres)})
            print(f"{pair.name}: " + ", ".join(f"{r['method']} {'ok' if r['success'] else 'FAIL'} "
                                                f"{r['time_s'] * 1e3:.1f} ms" for r in rows[-1 - len(methods):]),
                  file=sys.stderr)

    datasets = sorted({r["dataset"] for r in rows}) + ["all"]
    names = ["open3d-ransac-100k"] + [f"dfc-{m}" for m in methods]
    print("| dataset | method | recall | median solver time (ms) | Open3D / this (median ratio) |")
    print("|---|---|---|---|---|")
    for ds in datasets:
        sel = [r for r in rows if ds == "all" or r["dataset"] == ds]
        o3d_t = {r["pair"]: r["time_s"] for r in sel if r["method"] == names[0]}
        for name in names:
            rs = [r for r in sel if r["method"] == name]
            ok = sum(r["success"] for r in rs)
            med = statistics.median(r["time_s"] for r in rs) * 1e3
            ratio = statistics.median(o3d_t[r["pair"]] / r["time_s"] for r in rs)
            print(f"| {ds} | {name} | {ok}/{len(rs)} | {med:.1f} | {ratio:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
