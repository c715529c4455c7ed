#!/usr/bin/env python3
"""Time against problem size, dfc beside Open3D, in one run; writes two PNG plots and a table.

1. **Against the number of correspondences** (the solvers alone, from the same correspondences):
   one pair is voxel-downsampled at its ``voxel_m``, Open3D's normals and FPFH are computed, and a
   seeded sample of N source points is matched to its nearest target descriptor (Open3D's
   KDTreeFlann), for each N of ``--correspondences``. Open3D
   ``registration_ransac_based_on_correspondence`` (100k iterations, confidence 0.999, distance
   1.5 voxels, edge-length checker 0.9) is timed in-process; ``dfc solve`` on the same rows
   reports its own solver time (``timings_ms.solver``, plus ``timings_ms.network`` for method
   dfc: process start and file loading excluded on both sides).
2. **Against the number of points** (the whole pipeline, loading excluded): the same pair at each
   voxel size of ``--voxels`` (metres; tau = 2 voxels). Open3D: voxel + normals + FPFH + RANSAC
   100k; dfc: ``dfc register --json`` ``timings_ms.total`` (which leaves out ``timings_ms.load``). The x axis
   is the number of downsampled source points.

Each time is the median of ``--repeats`` runs. Both tools run on ``--threads`` threads.

    .venv-bench/bin/python scripts/plot_scaling.py ../shared/data/real/pairs.tsv \\
        --dfc target/release/dfc --out benchmarks/plots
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
from compare_open3d import read_manifest  # noqa: E402


def open3d_features(o3d, path: str, v: float):
    pcd = o3d.io.read_point_cloud(path)
    t0 = time.perf_counter()
    down = pcd.voxel_down_sample(v)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
    f = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100))
    return down, f, time.perf_counter() - t0


def ransac_on_correspondences(o3d, src, tgt, corres, v):
    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    reg.registration_ransac_based_on_correspondence(
        src, tgt, o3d.utility.Vector2iVector(corres), 1.5 * v,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    return time.perf_counter() - t0


def ransac_on_features(o3d, src, tgt, sf, tf, v):
    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    reg.registration_ransac_based_on_feature_matching(
        src, tgt, sf, tf, False, 1.5 * v, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    return time.perf_counter() - t0


def log_log_plot(plt, xs, lines, xlabel: str, ylabel: str, title: str, path: str) -> None:
    """One PNG: each (ys, label) of `lines` against xs, log-log, markers at the measurements."""
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for ys, label in lines:
        ax.plot(xs, ys, marker="o", label=label)
    ax.set(xscale="log", yscale="log", xlabel=xlabel, ylabel=ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_json(cmd: list[str]) -> dict:
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr.strip()}")
    return json.loads(out.stdout)["data"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("manifest")
    ap.add_argument("--dfc", required=True, metavar="BINARY")
    ap.add_argument("--pair", help="pair name (default: the first 3dmatch pair)")
    ap.add_argument("--methods", default="geometric,dfc", help="dfc solvers for the correspondence sweep")
    ap.add_argument("--correspondences", default="250,500,1000,2000,3000,5000")
    ap.add_argument("--voxels", default="0.1,0.075,0.05,0.04,0.03")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/plots", help="folder for the PNGs and scaling.json")
    a = ap.parse_args()
    os.environ["OMP_NUM_THREADS"] = str(a.threads)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    pairs = read_manifest(a.manifest)
    pair = next((p for p in pairs if (p.name == a.pair if a.pair else p.dataset == "3dmatch")), None)
    if pair is None:
        print("no such pair in the manifest", file=sys.stderr)
        return 2
    methods = [m for m in a.methods.split(",") if m]
    threads = ["--threads", str(a.threads)]
    med = statistics.median
    result = {"pair": pair.name, "threads": a.threads, "repeats": a.repeats, "open3d": o3d.__version__,
              "correspondences": [], "points": []}

    # 1. Solvers against N, from the same correspondences.
    v = pair.voxel_m
    (src, sf, _), (tgt, tf, _) = (open3d_features(o3d, pair.source, v), open3d_features(o3d, pair.target, v))
    tree = o3d.geometry.KDTreeFlann(tf)
    sfd = np.asarray(sf.data)
    sp, tp = np.asarray(src.points), np.asarray(tgt.points)
    with tempfile.TemporaryDirectory() as tmp:
        for n in [int(s) for s in a.correspondences.split(",")]:
            n = min(n, len(sp))
            chosen = np.sort(np.random.default_rng(0).choice(len(sp), n, replace=False))
            nn = np.array([tree.search_knn_vector_xd(sfd[:, i], 1)[1][0] for i in chosen])
            corres = np.stack([chosen, nn], axis=1).astype(np.int32)
            row = {"n": n, "open3d-ransac-100k_ms": 1e3 * med(
                ransac_on_correspondences(o3d, src, tgt, corres, v) for _ in range(a.repeats))}
            npy = os.path.join(tmp, "corr.npy")
            np.save(npy, np.concatenate([sp[chosen], tp[nn]], axis=1).astype(np.float32))
            for m in methods:
                ts = []
                for _ in range(a.repeats):
                    d = run_json([a.dfc, "solve", npy, "--inlier-threshold-m", str(2 * v), "--method", m,
                                  "--json", *threads])
                    ts.append(d["timings_ms"]["solver"] + d["timings_ms"].get("network", 0.0))
                row[f"dfc-{m}_ms"] = med(ts)
            result["correspondences"].append(row)
            print(f"N={n}: " + ", ".join(f"{k[:-3]} {x:.1f} ms" for k, x in row.items() if k != "n"),
                  file=sys.stderr)

    # 2. Whole pipeline against the number of points (loading excluded on both sides).
    for v in [float(s) for s in a.voxels.split(",")]:
        o3d_ts, dfc_ts, points = [], [], 0
        for _ in range(a.repeats):
            (s, f1, t1), (t, f2, t2) = open3d_features(o3d, pair.source, v), open3d_features(o3d, pair.target, v)
            points = len(s.points)
            o3d_ts.append(t1 + t2 + ransac_on_features(o3d, s, t, f1, f2, v))
            d = run_json([a.dfc, "register", pair.source, pair.target, "--voxel-size-m", str(v),
                          "--inlier-threshold-m", str(2 * v), "--json", *threads])
            dfc_ts.append(d["timings_ms"]["total"])
        row = {"voxel_m": v, "points": points, "open3d_ms": 1e3 * med(o3d_ts), "dfc_ms": med(dfc_ts)}
        result["points"].append(row)
        print(f"voxel {v} m: {points} points, Open3D {row['open3d_ms']:.0f} ms, dfc {row['dfc_ms']:.0f} ms",
              file=sys.stderr)

    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "scaling.json"), "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1)

    corr, pts = result["correspondences"], result["points"]
    solver_lines = [("open3d-ransac-100k_ms", "Open3D RANSAC 100k")] + [
        (f"dfc-{m}_ms", f"dfc {m}" + (" (network + solver)" if m == "dfc" else "")) for m in methods]
    log_log_plot(plt, [r["n"] for r in corr], [([r[k] for r in corr], label) for k, label in solver_lines],
                 "correspondences", "solver time (ms)",
                 f"Solvers on the same correspondences ({pair.name}, {a.threads} threads)",
                 os.path.join(a.out, "time_vs_correspondences.png"))
    log_log_plot(plt, [r["points"] for r in pts],
                 [([r["open3d_ms"] for r in pts], "Open3D: voxel + normals + FPFH + RANSAC 100k"),
                  ([r["dfc_ms"] for r in pts], "dfc register (default method)")],
                 "points after downsampling (source)", "time (ms)",
                 f"Whole pipeline, loading excluded ({pair.name}, {a.threads} threads)",
                 os.path.join(a.out, "time_vs_points.png"))

    print("| correspondences | " + " | ".join(k[:-3] + " (ms)" for k in result["correspondences"][0] if k != "n")
          + " |")
    print("|---" * len(result["correspondences"][0]) + "|")
    for r in result["correspondences"]:
        print(f"| {r['n']} | " + " | ".join(f"{x:.1f}" for k, x in r.items() if k != "n") + " |")
    print("\n| voxel (m) | points | Open3D (ms) | dfc (ms) | Open3D / dfc |\n|---|---|---|---|---|")
    for r in result["points"]:
        print(f"| {r['voxel_m']} | {r['points']} | {r['open3d_ms']:.0f} | {r['dfc_ms']:.0f} | "
              f"{r['open3d_ms'] / r['dfc_ms']:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
