#!/usr/bin/env python3
"""Open3D's FPFH against dfc's FPFH on identical points and normals, in one run.

For every cloud of a ``pairs.tsv`` manifest (each file once; v = its row's ``voxel_m``): Open3D
loads it, ``voxel_down_sample(v)``, estimates normals (``KDTreeSearchParamHybrid(2v, 30)``); then
both tools compute 33-bin FPFH of exactly those points and normals with radius 5v and at most 100
neighbours: Open3D ``compute_fpfh_feature`` and dfc's wheel ``dfc.fpfh(points, normals=...)``.
Times are the best of ``--repeats`` runs (the neighbour search is included in both: Open3D builds
its KD-tree inside the call, dfc builds its kiddo tree inside the call). Both run on ``--threads``
threads (OpenMP for Open3D, rayon for dfc: set before either library loads).

Agreement: per point, the largest absolute bin difference (histograms sum to 300: three 100 %
sub-histograms); reported as the median and 99th percentile over points, and the share of
points whose bins all agree within 1.0 (1 % of a sub-histogram).

    .venv-bench/bin/python scripts/compare_fpfh.py ../shared/data/real/pairs.tsv [--threads 2]
        [--repeats 3] [--datasets 3dmatch,kitti] [--limit N] [--json out.json]

Needs open3d-cpu and the dfc wheel in the same environment (scripts/requirements-bench.txt).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np


def read_clouds(manifest: str, datasets: set[str] | None, limit: int | None) -> list[tuple[str, str, float]]:
    """(dataset, absolute path, voxel) for each distinct cloud of the manifest, in file order."""
    base = os.path.dirname(os.path.abspath(manifest))
    rows, seen, per_dataset = [], set(), {}
    with open(manifest, encoding="utf-8") as f:
        header = None
        for line in f:
            if not line.strip() or line.startswith("#"):
                continue
            cols = line.rstrip("\n").split("\t")
            if header is None:
                header = cols
                continue
            r = dict(zip(header, cols))
            if datasets and r["dataset"] not in datasets:
                continue
            if limit is not None and per_dataset.get(r["dataset"], 0) >= limit:
                continue
            per_dataset[r["dataset"]] = per_dataset.get(r["dataset"], 0) + 1
            for key in ("source", "target"):
                path = os.path.join(base, r[key])
                if path not in seen:
                    seen.add(path)
                    rows.append((r["dataset"], path, float(r["voxel_m"])))
    return rows


def best_of(fn, repeats: int):
    out, best = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("manifest")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--datasets", help="comma-separated dataset labels to keep")
    ap.add_argument("--limit", type=int, help="at most N pairs per dataset")
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args()
    # Both thread pools read these when they start: before importing either library.
    os.environ["OMP_NUM_THREADS"] = str(a.threads)
    os.environ["RAYON_NUM_THREADS"] = str(a.threads)
    import open3d as o3d

    import dfc

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    keep = {d.strip() for d in a.datasets.split(",")} if a.datasets else None
    clouds = read_clouds(a.manifest, keep, a.limit)
    if not clouds:
        print("no clouds selected", file=sys.stderr)
        return 2
    rows = []
    for k, (dataset, path, v) in enumerate(clouds, start=1):
        pcd = o3d.io.read_point_cloud(path)
        down = pcd.voxel_down_sample(v)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
        pts = np.asarray(down.points).astype(np.float32)
        nrm = np.asarray(down.normals).astype(np.float32)
        # Open3D gets the float32-rounded points too, so both see identical inputs.
        same = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
        same.normals = o3d.utility.Vector3dVector(nrm.astype(np.float64))
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100)
        f_o3d, t_o3d = best_of(lambda: o3d.pipelines.registration.compute_fpfh_feature(same, param), a.repeats)
        f_dfc, t_dfc = best_of(lambda: dfc.fpfh(pts, radius_m=5 * v, max_neighbors=100, normals=nrm), a.repeats)
        ref = np.asarray(f_o3d.data).T  # (N, 33)
        diff = np.abs(ref - np.asarray(f_dfc, dtype=np.float64)).max(axis=1)
        row = {"dataset": dataset, "cloud": os.path.basename(path), "points": int(len(pts)),
               "open3d_ms": 1e3 * t_o3d, "dfc_ms": 1e3 * t_dfc, "ratio_dfc_over_open3d": t_dfc / t_o3d,
               "max_bin_diff_median": float(np.median(diff)),
               "max_bin_diff_p99": float(np.percentile(diff, 99)),
               "share_within_1": float((diff <= 1.0).mean())}
        rows.append(row)
        print(f"[{k}/{len(clouds)}] {dataset} {row['cloud']}: {row['points']} points, Open3D "
              f"{row['open3d_ms']:.1f} ms, dfc {row['dfc_ms']:.1f} ms (x{row['ratio_dfc_over_open3d']:.2f}), "
              f"max bin diff median {row['max_bin_diff_median']:.2e}", file=sys.stderr)

    print(f"FPFH on identical points and normals, {a.threads} threads, best of {a.repeats}: "
          f"Open3D {o3d.__version__} vs dfc {getattr(dfc, '__version__', '?')}\n")
    print("| dataset | clouds | points (median) | Open3D ms (median) | dfc ms (median) | dfc / Open3D "
          "(median) | max bin diff: median, p99 | points within 1.0 |")
    print("|---|---|---|---|---|---|---|---|")
    groups = {}
    for r in rows:
        groups.setdefault(r["dataset"], []).append(r)
    groups["all"] = rows
    for name, rs in groups.items():
        med = lambda key: statistics.median(r[key] for r in rs)  # noqa: E731
        print(f"| {name} | {len(rs)} | {med('points'):.0f} | {med('open3d_ms'):.1f} | {med('dfc_ms'):.1f} | "
              f"{med('ratio_dfc_over_open3d'):.2f} | {med('max_bin_diff_median'):.1e}, "
              f"{max(r['max_bin_diff_p99'] for r in rs):.1e} | "
              f"{100 * statistics.mean(r['share_within_1'] for r in rs):.1f} % |")
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump({"manifest": os.path.abspath(a.manifest), "threads": a.threads, "repeats": a.repeats,
                       "open3d": o3d.__version__, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
