#!/usr/bin/env python3
"""Compare dfc with Open3D's FPFH + RANSAC on a ``pairs.tsv`` manifest, in one run.

For every pair of the manifest (paths relative to the manifest's folder), with v = the row's voxel_m:

1. Open3D: load both PLYs, ``voxel_down_sample(v)``, normals (``KDTreeSearchParamHybrid(2v, 30)``),
   FPFH (``KDTreeSearchParamHybrid(5v, 100)``), then
   ``registration_ransac_based_on_feature_matching`` with the standard Open3D example settings:
   mutual_filter=False, distance threshold 1.5v, point-to-point estimation without scaling,
   ransac_n=3, checkers edge length 0.9 and distance 1.5v,
   ``RANSACConvergenceCriteria(100000, 0.999)`` (method ``open3d-ransac-100k``) and, with
   ``--ransac-4m``, ``RANSACConvergenceCriteria(4000000, 0.9999)`` (``open3d-ransac-4m``), each
   after ``o3d.utility.random.seed(seed)``; with ``--fgr`` also
   ``registration_fgr_based_on_feature_matching`` (``open3d-fgr``: maximum correspondence
   distance 0.5v, as in Open3D's global-registration tutorial).
   ``time`` is RANSAC alone ("features in, pose out": matching included, loading and FPFH
   excluded); ``total`` adds load + voxel + normals + FPFH of both clouds.
2. dfc, if ``--dfc BINARY`` is given: ``BINARY eval MANIFEST --json --methods geometric,ransac``,
   read as JSON Lines (objects ``{"type": "pair", "data": {...}}``; other lines are skipped).

Each pose is scored against the ground truth: RE = degrees(acos(clamp((trace(R_est^T R_gt) - 1) / 2)))
and TE = ||t_est - t_gt||; success iff RE < re_max_deg and TE < te_max_m. Recall counts every
selected pair (a pair dfc did not report counts as a failure); mean RE / TE are over successes.

Prints one markdown table per dataset (and one over all pairs), plus the median over pairs of
the per-pair time ratio dfc-method / open3d-ransac-100k. ``--json OUT`` also dumps every per-pair
result.

Usage::

    .venv-bench/bin/python scripts/compare_open3d.py ../shared/data/real/pairs.tsv \\
        [--dfc target/release/dfc] [--dfc-no-icp] [--ransac-4m] [--fgr] [--seeds 0,1,2] [--datasets 3dmatch,kitti] \\
        [--limit N] [--threads 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field

import numpy as np

O3D_100K = "open3d-ransac-100k"
O3D_4M = "open3d-ransac-4m"
O3D_FGR = "open3d-fgr"


@dataclass
class Pair:
    """One manifest row."""

    name: str
    dataset: str
    source: str  # absolute path
    target: str  # absolute path
    re_max_deg: float
    te_max_m: float
    voxel_m: float
    gt: np.ndarray  # 4x4, p_target = gt * p_source


@dataclass
class Result:
    """One method's outcome on one pair (times in seconds; None where not measured)."""

    name: str
    dataset: str
    method: str
    success: bool
    re_deg: float | None
    te_m: float | None
    time_s: float | None
    total_s: float | None = None
    seed: int | None = None
    extra: dict = field(default_factory=dict)


def read_tsv(path: str, needed: list[str], matrix: str) -> list[tuple[int, dict[str, str], np.ndarray]]:
    """Rows of a tab-separated file with a header that has the ``needed`` columns: per row, its line
    number, its fields by column, and column ``matrix`` (16 numbers) as a 4x4 float64 array."""
    rows = []
    with open(path, encoding="utf-8") as f:
        header = f.readline().rstrip("\r\n").split("\t")
        col = {c.strip(): i for i, c in enumerate(header)}
        missing = [c for c in needed if c not in col]
        if missing:
            raise ValueError(f"{path}: header lacks {missing}")
        for lineno, line in enumerate(f, start=2):
            line = line.rstrip("\r\n")
            if not line.strip() or line.startswith("#"):
                continue
            fld = line.split("\t")
            m = np.array([float(x) for x in fld[col[matrix]].split()], dtype=np.float64)
            if m.size != 16:
                raise ValueError(f"{path}:{lineno}: {matrix} needs 16 numbers, got {m.size}")
            rows.append((lineno, {c: fld[i] for c, i in col.items()}, m.reshape(4, 4)))
    return rows


def read_manifest(path: str) -> list[Pair]:
    """Parse a pairs.tsv manifest; source/target become absolute paths."""
    base = os.path.dirname(os.path.abspath(path))
    needed = ["name", "dataset", "source", "target", "re_max_deg", "te_max_m", "voxel_m",
              "target_from_source"]
    return [
        Pair(
            name=r["name"],
            dataset=r["dataset"],
            source=os.path.join(base, r["source"]),
            target=os.path.join(base, r["target"]),
            re_max_deg=float(r["re_max_deg"]),
            te_max_m=float(r["te_max_m"]),
            voxel_m=float(r["voxel_m"]),
            gt=gt,
        )
        for _, r, gt in read_tsv(path, needed, "target_from_source")
    ]


def write_manifest(path: str, pairs: list[Pair]) -> None:
    """Write pairs as a manifest with absolute paths (for handing a filtered selection to dfc)."""
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("name\tdataset\tsource\ttarget\tre_max_deg\tte_max_m\tvoxel_m\ttarget_from_source\n")
        for p in pairs:
            gt = " ".join(repr(float(x)) for x in p.gt.reshape(-1))
            f.write(f"{p.name}\t{p.dataset}\t{p.source}\t{p.target}\t{p.re_max_deg!r}\t"
                    f"{p.te_max_m!r}\t{p.voxel_m!r}\t{gt}\n")


def pose_errors(est: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    """(RE in degrees, TE in metres) of an estimated 4x4 pose against the ground truth."""
    cos = (np.trace(est[:3, :3].T @ gt[:3, :3]) - 1.0) / 2.0
    re = math.degrees(math.acos(min(1.0, max(-1.0, float(cos)))))
    te = float(np.linalg.norm(est[:3, 3] - gt[:3, 3]))
    return re, te


def run_open3d(o3d, pairs: list[Pair], seeds: list[int], ransac_4m: bool, fgr: bool = False) -> list[Result]:
    """Open3D FPFH + RANSAC (and FGR) on every pair; one result per (pair, method, seed)."""
    reg = o3d.pipelines.registration
    results = []
    for k, p in enumerate(pairs, start=1):
        v = p.voxel_m
        try:
            t0 = time.perf_counter()
            clouds = []
            for path in (p.source, p.target):
                pcd = o3d.io.read_point_cloud(path)
                if len(pcd.points) == 0:
                    raise RuntimeError(f"{path}: no points read")
                clouds.append(pcd)
            t_load = time.perf_counter() - t0
            t1 = time.perf_counter()
            downs, feats = [], []
            for pcd in clouds:
                down = pcd.voxel_down_sample(v)
                down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
                feats.append(reg.compute_fpfh_feature(
                    down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100)))
                downs.append(down)
            t_feat = time.perf_counter() - t1
        except Exception as exc:  # a broken pair must not stop the comparison
            print(f"[{k}/{len(pairs)}] {p.name}: Open3D failed: {exc}", file=sys.stderr)
            for method in [O3D_100K] + ([O3D_4M] if ransac_4m else []) + ([O3D_FGR] if fgr else []):
                for seed in seeds:
                    results.append(Result(p.name, p.dataset, method, False, None, None, None, None, seed,
                                          {"error": str(exc)}))
            continue
        configs = [(O3D_100K, 100000, 0.999)] + ([(O3D_4M, 4000000, 0.9999)] if ransac_4m else [])
        for method, max_iter, conf in configs:
            for seed in seeds:
                o3d.utility.random.seed(seed)
                dist = 1.5 * v
                t2 = time.perf_counter()
                res = reg.registration_ransac_based_on_feature_matching(
                    downs[0], downs[1], feats[0], feats[1], False, dist,
                    reg.TransformationEstimationPointToPoint(False), 3,
                    [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                     reg.CorrespondenceCheckerBasedOnDistance(dist)],
                    reg.RANSACConvergenceCriteria(max_iter, conf))
                t_ransac = time.perf_counter() - t2
                est = np.asarray(res.transformation)
                re, te = pose_errors(est, p.gt)
                ok = re < p.re_max_deg and te < p.te_max_m
                results.append(Result(
                    p.name, p.dataset, method, ok, re, te, t_ransac, t_load + t_feat + t_ransac, seed,
                    {"load_s": t_load, "features_s": t_feat, "fitness": res.fitness,
                     "inlier_rmse": res.inlier_rmse, "points": [len(d.points) for d in downs],
                     "transformation": est.tolist()}))
                print(f"[{k}/{len(pairs)}] {p.name} {method} seed {seed}: "
                      f"{'ok ' if ok else 'FAIL'} RE {re:.3f} deg TE {te:.4f} m "
                      f"ransac {t_ransac:.3f} s (load {t_load:.3f} s, features {t_feat:.3f} s)",
                      file=sys.stderr)
        if fgr:
            # FGR (Zhou et al. 2016) with the settings of Open3D's global-registration tutorial:
            # maximum correspondence distance 0.5 voxel, the rest Open3D's defaults. Deterministic:
            # one result (seed None), timed alone like RANSAC.
            t2 = time.perf_counter()
            res = reg.registration_fgr_based_on_feature_matching(
                downs[0], downs[1], feats[0], feats[1],
                reg.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * v))
            t_fgr = time.perf_counter() - t2
            est = np.asarray(res.transformation)
            re, te = pose_errors(est, p.gt)
            ok = re < p.re_max_deg and te < p.te_max_m
            for seed in seeds:  # the same result under every seed, so the tables line up
                results.append(Result(
                    p.name, p.dataset, O3D_FGR, ok, re, te, t_fgr, t_load + t_feat + t_fgr, seed,
                    {"load_s": t_load, "features_s": t_feat, "fitness": res.fitness,
                     "transformation": est.tolist()}))
            print(f"[{k}/{len(pairs)}] {p.name} {O3D_FGR}: {'ok ' if ok else 'FAIL'} RE {re:.3f} deg "
                  f"TE {te:.4f} m fgr {t_fgr:.3f} s", file=sys.stderr)
    return results


def parse_dfc_output(text: str, pairs: list[Pair]) -> tuple[list[Result], list[str]]:
    """Parse dfc's JSON Lines; returns (results, warnings). Non-pair and malformed lines are skipped."""
    datasets = {p.name: p.dataset for p in pairs}
    results, warnings = [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            warnings.append(f"line {lineno}: not JSON: {line[:80]}")
            continue
        if not isinstance(obj, dict) or obj.get("type") != "pair":
            continue
        d = obj.get("data")
        if not isinstance(d, dict) or "name" not in d or "method" not in d:
            warnings.append(f"line {lineno}: pair line without data.name/data.method")
            continue

        def num(obj, key):
            val = obj.get(key) if isinstance(obj, dict) else None
            return float(val) if isinstance(val, (int, float)) and not isinstance(val, bool) else None

        gt = d.get("gt")
        time_ms = num(d.get("timings_ms"), "total")
        name = str(d["name"])
        results.append(Result(
            name=name,
            dataset=datasets.get(name, str(d.get("dataset", "?"))),
            method="dfc-" + str(d["method"]),
            success=bool(d.get("success", False)),
            re_deg=num(gt, "re_deg"),
            te_m=num(gt, "te_m"),
            time_s=time_ms / 1000.0 if time_ms is not None else None,
            extra={k: v for k, v in d.items()
                   if k not in ("name", "dataset", "method", "success", "gt")},
        ))
    return results, warnings


def run_dfc(binary: str, manifest: str, methods: str, timeout: float,
            extra: list[str] | None = None) -> tuple[str, int, float]:
    """Run ``binary eval manifest --json --methods methods [extra]``: (stdout, exit code, wall seconds)."""
    cmd = [binary, "eval", manifest, "--json", "--methods", methods] + (extra or [])
    print("running: " + " ".join(cmd), file=sys.stderr)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    if proc.stderr.strip():
        tail = "\n".join(proc.stderr.strip().splitlines()[-20:])
        print(f"dfc stderr (last lines):\n{tail}", file=sys.stderr)
    return proc.stdout, proc.returncode, wall


def fmt(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def method_rows(results: list[Result], pairs: list[Pair], methods: list[str], seeds: list[int]) -> list[str]:
    """Markdown table rows for the given pairs: one row per method."""
    names = {p.name for p in pairs}
    rows = []
    for method in methods:
        rs = [r for r in results if r.method == method and r.name in names]
        method_seeds = sorted({r.seed for r in rs if r.seed is not None})
        if method_seeds and len(seeds) > 1:
            counts = [sum(r.success for r in rs if r.seed == s) for s in method_seeds]
            recall = ",".join(str(c) for c in counts) + f" / {len(pairs)}"
            recall_pct = 100.0 * sum(counts) / (len(pairs) * len(method_seeds))
        else:
            # One result per pair; a pair the method did not report counts as a failure.
            succ = {r.name for r in rs if r.success}
            recall = f"{len(succ)} / {len(pairs)}"
            recall_pct = 100.0 * len(succ) / len(pairs)
            missing = len(names - {r.name for r in rs})
            if missing:
                recall += f" ({missing} missing)"
        good = [r for r in rs if r.success]
        mean_re = statistics.fmean([r.re_deg for r in good if r.re_deg is not None]) if good else None
        mean_te = statistics.fmean([r.te_m for r in good if r.te_m is not None]) if good else None
        times = [r.time_s for r in rs if r.time_s is not None]
        totals = [r.total_s for r in rs if r.total_s is not None]
        rows.append(f"| {method} | {recall} | {recall_pct:.1f} % | {fmt(mean_re, 3)} | "
                    f"{fmt(None if mean_te is None else 100 * mean_te, 2)} | "
                    f"{fmt(statistics.median(times) if times else None, 3)} | "
                    f"{fmt(statistics.median(totals) if totals else None, 3)} |")
    return rows


def ratio_lines(results: list[Result], pairs: list[Pair], dfc_methods: list[str]) -> list[str]:
    """Median over pairs of the per-pair time ratios dfc-method / open3d-ransac-100k."""
    names = {p.name for p in pairs}
    base, base_total = {}, {}
    for r in results:
        if r.method == O3D_100K and r.name in names and r.time_s is not None:
            base.setdefault(r.name, []).append(r.time_s)
            base_total.setdefault(r.name, []).append(r.total_s)
    lines = []
    for method in dfc_methods:
        ratios, ratios_total = [], []
        for r in results:
            if r.method == method and r.name in base and r.time_s is not None:
                ratios.append(r.time_s / statistics.median(base[r.name]))
                ratios_total.append(r.time_s / statistics.median(base_total[r.name]))
        if ratios:
            lines.append(f"- {method} / {O3D_100K}: median time ratio {statistics.median(ratios):.3f} "
                         f"against its RANSAC time, {statistics.median(ratios_total):.3f} against its "
                         f"total pipeline time ({len(ratios)} pairs)")
    return lines


def report(results: list[Result], pairs: list[Pair], methods: list[str], seeds: list[int]) -> str:
    """The markdown report: one table per dataset, then all pairs together."""
    dfc_methods = [m for m in methods if m.startswith("dfc-")]
    out = []
    groups = []
    for ds in dict.fromkeys(p.dataset for p in pairs):
        groups.append((ds, [p for p in pairs if p.dataset == ds]))
    if len(groups) > 1:
        groups.append(("all", pairs))
    for ds, ps in groups:
        out.append(f"### {ds} ({len(ps)} pairs)")
        out.append("")
        out.append("| method | successes | recall | mean RE (deg) | mean TE (cm) | median time (s) | "
                   "median total (s) |")
        out.append("|---|---|---|---|---|---|---|")
        out.extend(method_rows(results, ps, methods, seeds))
        ratios = ratio_lines(results, ps, dfc_methods)
        if ratios:
            out.append("")
            out.extend(ratios)
        out.append("")
    out.append("time: Open3D = RANSAC alone (features in, pose out, matching included); dfc = its "
               "reported timings_ms.total. total: Open3D's load + voxel + normals + FPFH + RANSAC. "
               "Mean RE/TE over successful pairs only.")
    if len(seeds) > 1:
        out.append(f"Open3D seeds {','.join(map(str, seeds))}: successes listed per seed; recall, "
                   "means and medians over all seeds.")
    return "\n".join(out) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("manifest", help="pairs.tsv (paths relative to its folder)")
    parser.add_argument("--dfc", metavar="BINARY", help="dfc executable to run in the same session")
    parser.add_argument("--dfc-methods", default="geometric,ransac", help="value of dfc's --methods")
    parser.add_argument("--dfc-timeout", type=float, default=3600.0, help="seconds")
    parser.add_argument("--dfc-no-icp", action="store_true",
                        help="also run dfc with --no-refine (methods dfc-NAME-noicp)")
    parser.add_argument("--no-open3d", action="store_true", help="skip Open3D (dfc only)")
    parser.add_argument("--ransac-4m", action="store_true",
                        help="also run RANSACConvergenceCriteria(4000000, 0.9999)")
    parser.add_argument("--fgr", action="store_true",
                        help="also run Open3D's FGR (maximum correspondence distance 0.5 voxel)")
    parser.add_argument("--seeds", default="0", help="comma-separated Open3D RANSAC seeds (default 0)")
    parser.add_argument("--datasets", help="comma-separated dataset labels to keep")
    parser.add_argument("--limit", type=int, help="keep at most N pairs per dataset")
    parser.add_argument("--threads", type=int, default=2, help="OpenMP threads for Open3D (default 2)")
    parser.add_argument("--json", metavar="OUT", help="also write per-pair results as JSON")
    args = parser.parse_args()

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    all_pairs = read_manifest(args.manifest)
    pairs = all_pairs
    if args.datasets:
        keep = {d.strip() for d in args.datasets.split(",") if d.strip()}
        pairs = [p for p in pairs if p.dataset in keep]
    if args.limit is not None:
        seen: dict[str, int] = {}
        limited = []
        for p in pairs:
            if seen.get(p.dataset, 0) < args.limit:
                limited.append(p)
                seen[p.dataset] = seen.get(p.dataset, 0) + 1
        pairs = limited
    if not pairs:
        print("no pairs selected", file=sys.stderr)
        return 2

    results: list[Result] = []
    methods: list[str] = []
    if not args.no_open3d:
        # OpenMP reads this when the library initialises, so set it before importing Open3D.
        os.environ["OMP_NUM_THREADS"] = str(args.threads)
        import open3d as o3d

        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        methods += [O3D_100K] + ([O3D_4M] if args.ransac_4m else []) + ([O3D_FGR] if args.fgr else [])
        results += run_open3d(o3d, pairs, seeds, args.ransac_4m, args.fgr)

    dfc_info = None
    if args.dfc:
        with tempfile.TemporaryDirectory(prefix="dfc-compare-") as tmp:
            manifest = os.path.abspath(args.manifest)
            if len(pairs) != len(all_pairs):
                manifest = os.path.join(tmp, "pairs.tsv")
                write_manifest(manifest, pairs)
            try:
                stdout, code, wall = run_dfc(args.dfc, manifest, args.dfc_methods, args.dfc_timeout)
            except (OSError, subprocess.TimeoutExpired) as exc:
                print(f"dfc could not run: {exc}", file=sys.stderr)
                stdout, code, wall = "", None, None
            noicp = ""
            if args.dfc_no_icp:
                try:
                    noicp, _, _ = run_dfc(args.dfc, manifest, args.dfc_methods, args.dfc_timeout, ["--no-refine"])
                except (OSError, subprocess.TimeoutExpired) as exc:
                    print(f"dfc --no-refine could not run: {exc}", file=sys.stderr)
        dfc_results, warnings = parse_dfc_output(stdout, pairs)
        if noicp:
            extra_results, extra_warnings = parse_dfc_output(noicp, pairs)
            for r in extra_results:
                r.method += "-noicp"
            dfc_results += extra_results
            warnings += extra_warnings
        for w in warnings[:20]:
            print(f"dfc output: {w}", file=sys.stderr)
        if code not in (0, None):
            print(f"dfc exited with status {code}", file=sys.stderr)
        dfc_results = [r for r in dfc_results if r.name in {p.name for p in pairs}]
        results += dfc_results
        found = list(dict.fromkeys(r.method for r in dfc_results))
        wanted = ["dfc-" + m.strip() for m in args.dfc_methods.split(",") if m.strip()]
        if args.dfc_no_icp:
            wanted += [w + "-noicp" for w in wanted]
        methods += found + [m for m in wanted if m not in found]
        dfc_info = {"binary": args.dfc, "exit_code": code, "wall_s": wall, "warnings": warnings}

    text = report(results, pairs, methods, seeds)
    print(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"manifest": os.path.abspath(args.manifest), "seeds": seeds, "threads": args.threads,
                       "methods": methods, "dfc": dfc_info, "report_markdown": text,
                       "results": [asdict(r) for r in results]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
