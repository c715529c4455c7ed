#!/usr/bin/env python3
"""Compare ``dfc multiway`` with Open3D's multiway pipeline on ``sequence.tsv`` files, in one run.

A sequence.tsv has the tab-separated header ``name cloud world_from_fragment`` (16 row-major numbers,
``p_world = T p_fragment``; cloud paths relative to the file). For every sequence and every seed:

1. dfc: ``BINARY multiway --gt SEQUENCE.tsv --preset P --json --seed S --threads T [--dfc-args]``;
   its ``gt`` block (ATE, rotation RMSE) is printed and cross-checked against this script's own
   computation from the poses dfc reports (a disagreement is printed as a warning).
2. Open3D, following ``../shared/PEERS.md`` ("Multiway"), voxel V (0.05 m for preset indoor, 0.003 m
   for object, or ``--voxel``): per fragment ``voxel_down_sample(V)``, normals
   ``KDTreeSearchParamHybrid(2V, 30)``, FPFH ``KDTreeSearchParamHybrid(5V, 100)``. Every pair i < j
   is registered globally, source i onto target j: RANSAC
   (``registration_ransac_based_on_feature_matching``, mutual_filter False, distance 1.5V,
   ``TransformationEstimationPointToPoint(False)``, ransac_n 3, checkers edge length 0.9 and
   distance 1.5V, ``RANSACConvergenceCriteria(100000, 0.999)``) or, with ``--pairwise fgr``, FGR
   (``registration_fgr_based_on_feature_matching``, maximum correspondence distance 0.5V as in
   ``scripts/compare_open3d.py``), then point-to-plane ICP at 1.5V (default convergence criteria)
   and ``get_information_matrix_from_point_clouds`` at 1.5V. A pair becomes an edge when its overlap
   information[5,5] / min(points of the two downsampled clouds) is at least 0.3: consecutive
   fragments as odometry edges (uncertain=False), the others as loop closures (uncertain=True).
   Nodes start from the chained odometry (as in Open3D's multiway tutorial; a consecutive pair
   below 0.3 contributes the identity to the chain). Then ``global_optimization`` with
   ``GlobalOptimizationLevenbergMarquardt()``, ``GlobalOptimizationConvergenceCriteria()`` and
   ``GlobalOptimizationOption(max_correspondence_distance=1.5V, edge_prune_threshold=0.25,
   preference_loop_closure=5.0, reference_node=0)``. ``o3d.utility.random.seed(S)`` before every pair's
   global registration (so a pair's result does not depend on the pairs before it).

Errors, for both tools the same way dfc computes them: ATE = RMSE of the fragment origins
(translations of world_from_fragment) after the best rigid alignment (Kabsch, no scale) of the
estimated origins onto the true ones; rotation error per fragment = angle between
T0_gt^-1 Ti_gt and T0_est^-1 Ti_est, RMS (and max) over the fragments, degrees.

Wall time: dfc = the subprocess, start to exit (load, describe, pairwise, graph); Open3D = load +
downsampling + normals + FPFH + every pair + pose graph, in this process. The ratio column is
Open3D's wall time over dfc's for the same sequence and seed. Open3D runs with OMP_NUM_THREADS and
dfc with --threads both set to ``--threads`` (default 2).

Usage::

    .venv-bench/bin/python scripts/compare_open3d_multiway.py \\
        ../shared/data/multiway/redkitchen4/sequence.tsv ../shared/data/multiway/bunny6/sequence.tsv \\
        [--dfc target/release/dfc] [--dfc-args "--method geometric"] [--preset auto|indoor|object] \\
        [--voxel V] [--pairwise ransac,fgr] [--seeds 0,1,2] [--threads 2] [--no-open3d] [--no-dfc] \\
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_open3d import fmt, read_tsv  # noqa: E402  (shared with the pairwise comparison)

VOXEL_BY_PRESET = {"indoor": 0.05, "object": 0.003}
OVERLAP_MIN = 0.3
DFC = "dfc"
O3D_RANSAC = "open3d-ransac-100k"
O3D_FGR = "open3d-fgr"


@dataclass
class Fragment:
    name: str
    cloud: str  # absolute path
    world_from_fragment: np.ndarray  # 4x4


@dataclass
class Sequence:
    path: str
    label: str
    fragments: list[Fragment]
    preset: str = ""


@dataclass
class Run:
    """One method's outcome on one sequence with one seed (times in seconds)."""

    sequence: str
    method: str
    seed: int
    ate_cm: float | None
    rotation_rmse_deg: float | None
    rotation_max_deg: float | None
    wall_s: float | None
    edges: str = ""  # kept / pairs
    poses: list | None = None  # world_from_fragment per fragment, 4x4 lists
    extra: dict = field(default_factory=dict)


def read_sequence(path: str) -> Sequence:
    """Parse a sequence.tsv; cloud paths become absolute."""
    base = os.path.dirname(os.path.abspath(path))
    frags = [Fragment(r["name"], os.path.normpath(os.path.join(base, r["cloud"])), t)
             for _, r, t in read_tsv(path, ["name", "cloud", "world_from_fragment"], "world_from_fragment")]
    if len(frags) < 2:
        raise ValueError(f"{path}: a sequence needs two or more fragments")
    label = os.path.basename(os.path.dirname(os.path.abspath(path))) or os.path.basename(path)
    return Sequence(os.path.abspath(path), label, frags)


def rotation_angle_deg(r: np.ndarray) -> float:
    cos = (np.trace(r) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, float(cos)))))


def trajectory_error(est: list[np.ndarray], gt: list[np.ndarray]) -> tuple[float, float, float]:
    """(ATE m, rotation RMSE deg, rotation max deg), defined as in dfc's metrics::trajectory_error."""
    pe = np.array([t[:3, 3] for t in est], dtype=np.float64)
    pt = np.array([t[:3, 3] for t in gt], dtype=np.float64)
    pe_c, pt_c = pe - pe.mean(axis=0), pt - pt.mean(axis=0)
    # Kabsch: the rotation R minimising sum |R pe_c - pt_c|^2.
    u, _, vt = np.linalg.svd(pe_c.T @ pt_c)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    ate = math.sqrt(float(np.mean(np.sum((pe_c @ r.T - pt_c) ** 2, axis=1))))
    e0, g0 = np.linalg.inv(est[0]), np.linalg.inv(gt[0])
    angles = [rotation_angle_deg(((e0 @ e)[:3, :3]).T @ (g0 @ g)[:3, :3]) for e, g in zip(est, gt)]
    return ate, math.sqrt(statistics.fmean(a * a for a in angles)), max(angles)


def choose_preset(o3d, seq: Sequence, preset: str) -> str:
    """The preset itself, or with ``auto``: object when the first cloud's bounding-box diagonal is under 1 m."""
    if preset != "auto":
        return preset
    pcd = o3d.io.read_point_cloud(seq.fragments[0].cloud)
    pts = np.asarray(pcd.points)
    if len(pts) == 0:
        raise RuntimeError(f"{seq.fragments[0].cloud}: no points read")
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    return "object" if diag < 1.0 else "indoor"


def run_open3d_once(o3d, seq: Sequence, voxel: float, pairwise: str, seed: int) -> Run:
    """Open3D's multiway pipeline on one sequence with one seed (PEERS.md, "Multiway")."""
    reg = o3d.pipelines.registration
    v = voxel
    dist = 1.5 * v
    t0 = time.perf_counter()
    downs, feats = [], []
    for fr in seq.fragments:
        pcd = o3d.io.read_point_cloud(fr.cloud)
        if len(pcd.points) == 0:
            raise RuntimeError(f"{fr.cloud}: no points read")
        down = pcd.voxel_down_sample(v)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
        feats.append(reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100)))
        downs.append(down)
    t_features = time.perf_counter() - t0

    n = len(downs)
    t1 = time.perf_counter()
    pose_graph = reg.PoseGraph()
    odometry = np.identity(4)
    pose_graph.nodes.append(reg.PoseGraphNode(odometry))
    pairs, kept_odometry, kept_loops = [], 0, 0
    for i in range(n):
        for j in range(i + 1, n):
            src, tgt = downs[i], downs[j]
            # Seeded before every pair, as in scripts/compare_open3d.py: each pair sees the same random
            # stream whatever the order (this reproduces ../shared/PEERS.md's numbers; seeding once per
            # run does not: 1.65 cm on redkitchen4, bunny6 right on 2 seeds of 3).
            o3d.utility.random.seed(seed)
            if pairwise == "ransac":
                res = reg.registration_ransac_based_on_feature_matching(
                    src, tgt, feats[i], feats[j], False, dist,
                    reg.TransformationEstimationPointToPoint(False), 3,
                    [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                     reg.CorrespondenceCheckerBasedOnDistance(dist)],
                    reg.RANSACConvergenceCriteria(100000, 0.999))
            else:
                res = reg.registration_fgr_based_on_feature_matching(
                    src, tgt, feats[i], feats[j],
                    reg.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * v))
            icp = reg.registration_icp(src, tgt, dist, res.transformation,
                                       reg.TransformationEstimationPointToPlane())
            trans = np.asarray(icp.transformation).copy()
            info = np.asarray(reg.get_information_matrix_from_point_clouds(src, tgt, dist, trans)).copy()
            overlap = float(info[5, 5]) / min(len(src.points), len(tgt.points))
            edge = overlap >= OVERLAP_MIN
            # The pair's own error (target_from_source against the truth), for the record.
            gt_ij = np.linalg.inv(seq.fragments[j].world_from_fragment) @ seq.fragments[i].world_from_fragment
            pairs.append({"source": seq.fragments[i].name, "target": seq.fragments[j].name,
                          "overlap": overlap, "edge": edge, "fitness": icp.fitness,
                          "re_deg": rotation_angle_deg(trans[:3, :3].T @ gt_ij[:3, :3]),
                          "te_m": float(np.linalg.norm(trans[:3, 3] - gt_ij[:3, 3]))})
            if j == i + 1:
                # Odometry: the node of fragment j starts from the chain (identity where the pair failed).
                if edge:
                    odometry = trans @ odometry
                pose_graph.nodes.append(reg.PoseGraphNode(np.linalg.inv(odometry)))
                if edge:
                    pose_graph.edges.append(reg.PoseGraphEdge(i, j, trans, info, uncertain=False))
                    kept_odometry += 1
            elif edge:
                pose_graph.edges.append(reg.PoseGraphEdge(i, j, trans, info, uncertain=True))
                kept_loops += 1
    t_pairs = time.perf_counter() - t1

    t2 = time.perf_counter()
    edges_before = len(pose_graph.edges)
    option = reg.GlobalOptimizationOption(max_correspondence_distance=dist, edge_prune_threshold=0.25,
                                          preference_loop_closure=5.0, reference_node=0)
    reg.global_optimization(pose_graph, reg.GlobalOptimizationLevenbergMarquardt(),
                            reg.GlobalOptimizationConvergenceCriteria(), option)
    t_graph = time.perf_counter() - t2
    wall = time.perf_counter() - t0

    est = [np.asarray(node.pose).copy() for node in pose_graph.nodes]
    ate, rot, rot_max = trajectory_error(est, [f.world_from_fragment for f in seq.fragments])
    method = O3D_RANSAC if pairwise == "ransac" else O3D_FGR
    return Run(seq.label, method, seed, 100 * ate, rot, rot_max, wall,
               f"{len(pose_graph.edges)}/{len(pairs)}", [e.tolist() for e in est],
               {"voxel_m": v, "features_s": t_features, "pairwise_s": t_pairs, "graph_s": t_graph,
                "edges_before_optimisation": edges_before, "odometry_edges": kept_odometry,
                "loop_closures": kept_loops, "pairs": pairs})


def run_dfc_once(binary: str, seq: Sequence, seed: int, threads: int, extra: list[str],
                 timeout: float) -> tuple[Run, list[str]]:
    """``dfc multiway --gt`` on one sequence with one seed; returns (run, warnings)."""
    cmd = [binary, "multiway", "--gt", seq.path, "--json"]
    if "--preset" not in extra:
        cmd += ["--preset", seq.preset]
    if "--seed" not in extra:
        cmd += ["--seed", str(seed)]
    if "--threads" not in extra:
        cmd += ["--threads", str(threads)]
    cmd += extra
    print("running: " + " ".join(shlex.quote(c) for c in cmd), file=sys.stderr)
    warnings = []
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return Run(seq.label, DFC, seed, None, None, None, None, extra={"error": str(exc)}), [f"dfc could not run: {exc}"]
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: some fragment unregistered, the JSON still comes
        tail = "\n".join(proc.stderr.strip().splitlines()[-20:])
        warnings.append(f"dfc exited with status {proc.returncode}:\n{tail}")
    obj = None
    for line in proc.stdout.splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            cand = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(cand, dict) and cand.get("type") == "multiway" and isinstance(cand.get("data"), dict):
            obj = cand["data"]
    if obj is None:
        warnings.append(f"{seq.label} seed {seed}: no multiway JSON object in dfc's output")
        return Run(seq.label, DFC, seed, None, None, None, wall, extra={"exit_code": proc.returncode}), warnings
    gt = obj.get("gt") or {}
    frags = obj.get("fragments") or []
    poses = [np.array(f["world_from_fragment"], dtype=np.float64) for f in frags]
    mine = None
    if len(poses) == len(seq.fragments):
        mine = trajectory_error(poses, [f.world_from_fragment for f in seq.fragments])
        theirs = (gt.get("ate_m"), gt.get("rotation_rmse_deg"), gt.get("rotation_max_deg"))
        for what, a, b, tol in (("ATE cm", None if theirs[0] is None else 100 * theirs[0], 100 * mine[0], 0.01),
                                ("rotation RMSE deg", theirs[1], mine[1], 0.01),
                                ("rotation max deg", theirs[2], mine[2], 0.01)):
            if a is None:
                warnings.append(f"{seq.label} seed {seed}: dfc reports no {what}")
            elif abs(a - b) > tol:
                warnings.append(f"{seq.label} seed {seed}: dfc's {what} {a:.4f} disagrees with "
                                f"this script's {b:.4f} from dfc's poses")
    else:
        warnings.append(f"{seq.label} seed {seed}: dfc reports {len(poses)} poses for {len(seq.fragments)} fragments")

    def num(d, k):
        x = d.get(k)
        return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else None

    ate_m = num(gt, "ate_m")
    run = Run(seq.label, DFC, seed, None if ate_m is None else 100 * ate_m, num(gt, "rotation_rmse_deg"),
              num(gt, "rotation_max_deg"), wall, f"{obj.get('kept', '?')}/{obj.get('pairs', '?')}",
              [p.tolist() for p in poses],
              {"exit_code": proc.returncode, "command": cmd, "timings_ms": obj.get("timings_ms"),
               "voxel_size_m": obj.get("voxel_size_m"), "unregistered": obj.get("unregistered"),
               "verified": obj.get("verified"), "pruned": obj.get("pruned"),
               "inconsistent": obj.get("inconsistent"),
               "own_check": None if mine is None else {"ate_cm": 100 * mine[0], "rotation_rmse_deg": mine[1],
                                                       "rotation_max_deg": mine[2]}})
    return run, warnings


def report(runs: list[Run], seqs: list[Sequence], methods: list[str], seeds: list[int]) -> str:
    """The markdown table (one row per sequence, method and seed) and per-method medians."""
    by_key = {(r.sequence, r.method, r.seed): r for r in runs}
    out = ["| sequence | method | seed | ATE cm | rotation RMSE deg | wall time s | Open3D / dfc time | edges kept |",
           "|---|---|---|---|---|---|---|---|"]
    for s in seqs:
        for m in methods:
            for seed in seeds:
                r = by_key.get((s.label, m, seed))
                if r is None:
                    continue
                d = by_key.get((s.label, DFC, seed))
                ratio = "-"
                if m != DFC and d is not None and d.wall_s and r.wall_s is not None:
                    ratio = f"{r.wall_s / d.wall_s:.1f}"
                name = f"{s.label} ({len(s.fragments)}, {s.preset})"
                out.append(f"| {name} | {m} | {seed} | {fmt(r.ate_cm, 2)} | {fmt(r.rotation_rmse_deg, 2)} | "
                           f"{fmt(r.wall_s, 2)} | {ratio} | {r.edges or '-'} |")
    out.append("")
    out.append("Medians over seeds:")
    out.append("")
    for s in seqs:
        for m in methods:
            rs = [by_key[(s.label, m, x)] for x in seeds if (s.label, m, x) in by_key]
            if not rs:
                continue
            ates = [r.ate_cm for r in rs if r.ate_cm is not None]
            rots = [r.rotation_rmse_deg for r in rs if r.rotation_rmse_deg is not None]
            walls = [r.wall_s for r in rs if r.wall_s is not None]
            out.append(f"- {s.label} {m}: ATE {fmt(statistics.median(ates) if ates else None, 2)} cm, "
                       f"rotation RMSE {fmt(statistics.median(rots) if rots else None, 2)} deg, "
                       f"wall {fmt(statistics.median(walls) if walls else None, 2)} s")
    out.append("")
    out.append("ATE: RMSE of fragment origins after the best rigid alignment; rotation: per fragment, in the "
               "first fragment's frame, RMS over fragments. Wall time: dfc = the process; Open3D = load + "
               "features + all pairs + pose graph. Ratio: Open3D wall / dfc wall, same sequence and seed. "
               "Edges kept: after pruning / all pairs.")
    return "\n".join(out) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+", help="sequence.tsv files (cloud paths relative to each file)")
    parser.add_argument("--dfc", metavar="BINARY", default="target/release/dfc",
                        help="dfc executable (default target/release/dfc)")
    parser.add_argument("--dfc-args", default="", help='extra arguments for dfc multiway, one string ("--method geometric")')
    parser.add_argument("--dfc-timeout", type=float, default=3600.0, help="seconds")
    parser.add_argument("--no-dfc", action="store_true", help="skip dfc (Open3D only)")
    parser.add_argument("--no-open3d", action="store_true", help="skip Open3D's pipeline (dfc only)")
    parser.add_argument("--preset", choices=["auto", "indoor", "object"], default="auto",
                        help="dfc's --preset and Open3D's voxel (indoor 0.05 m, object 0.003 m); auto: object "
                             "when the first cloud's bounding-box diagonal is under 1 m (default)")
    parser.add_argument("--voxel", type=float, help="Open3D's voxel V in metres (default: from the preset)")
    parser.add_argument("--pairwise", default="ransac",
                        help="Open3D's global pairwise registration: ransac, fgr or ransac,fgr (default ransac)")
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds, for both tools (default 0,1,2)")
    parser.add_argument("--threads", type=int, default=2, help="OpenMP threads for Open3D, --threads for dfc (default 2)")
    parser.add_argument("--json", metavar="OUT", help="also write every run (poses, pairs, timings) as JSON")
    args = parser.parse_args()

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    pairwise = [p.strip() for p in args.pairwise.split(",") if p.strip()]
    bad = [p for p in pairwise if p not in ("ransac", "fgr")]
    if bad or not pairwise:
        parser.error(f"--pairwise: unknown {bad}; use ransac, fgr or ransac,fgr")
    if not seeds:
        parser.error("--seeds: give one or more")
    dfc_extra = shlex.split(args.dfc_args)
    seqs = [read_sequence(p) for p in args.sequences]
    labels = [s.label for s in seqs]
    for k, s in enumerate(seqs):  # two sequences in folders of the same name: keep the labels apart
        if labels.count(s.label) > 1:
            s.label = f"{s.label}#{k + 1}"

    # OpenMP reads this when the library initialises, so set it before importing Open3D.
    os.environ["OMP_NUM_THREADS"] = str(args.threads)
    import open3d as o3d  # also reads the first cloud for --preset auto

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    for s in seqs:
        s.preset = choose_preset(o3d, s, args.preset)

    runs: list[Run] = []
    warnings: list[str] = []
    methods: list[str] = []
    if not args.no_dfc:
        methods.append(DFC)
        for s in seqs:
            for seed in seeds:
                run, w = run_dfc_once(args.dfc, s, seed, args.threads, dfc_extra, args.dfc_timeout)
                runs.append(run)
                warnings += w
                for line in w:
                    print("warning: " + line, file=sys.stderr)
                print(f"{s.label} dfc seed {seed}: ATE {fmt(run.ate_cm, 2)} cm rotation RMSE "
                      f"{fmt(run.rotation_rmse_deg, 2)} deg wall {fmt(run.wall_s, 2)} s edges {run.edges}",
                      file=sys.stderr)
    if not args.no_open3d:
        for pw in pairwise:
            methods.append(O3D_RANSAC if pw == "ransac" else O3D_FGR)
        for s in seqs:
            voxel = args.voxel if args.voxel is not None else VOXEL_BY_PRESET[s.preset]
            for pw in pairwise:
                for seed in seeds:
                    try:
                        run = run_open3d_once(o3d, s, voxel, pw, seed)
                    except Exception as exc:  # a broken sequence must not stop the comparison
                        msg = f"{s.label} {pw} seed {seed}: Open3D failed: {exc}"
                        print("warning: " + msg, file=sys.stderr)
                        warnings.append(msg)
                        run = Run(s.label, O3D_RANSAC if pw == "ransac" else O3D_FGR, seed, None, None, None,
                                  None, extra={"error": str(exc)})
                    runs.append(run)
                    print(f"{s.label} {run.method} seed {seed}: ATE {fmt(run.ate_cm, 2)} cm rotation RMSE "
                          f"{fmt(run.rotation_rmse_deg, 2)} deg wall {fmt(run.wall_s, 2)} s edges {run.edges}",
                          file=sys.stderr)

    text = report(runs, seqs, methods, seeds)
    if not args.no_dfc:
        text += (f"dfc: `{args.dfc} multiway --gt SEQUENCE.tsv --json --preset P --seed S --threads {args.threads}"
                 + (f" {' '.join(shlex.quote(a) for a in dfc_extra)}" if dfc_extra else "") + "`.\n")
    if warnings:
        text += "\nWarnings:\n\n" + "\n".join("- " + w for w in warnings) + "\n"
    elif not args.no_dfc:
        text += "\ndfc's ATE and rotation errors agree with this script's computation from dfc's poses (0.01 tolerance).\n"
    print(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"sequences": [{"path": s.path, "label": s.label, "preset": s.preset,
                                      "fragments": [x.name for x in s.fragments]} for s in seqs],
                       "seeds": seeds, "threads": args.threads, "methods": methods,
                       "dfc": None if args.no_dfc else {"binary": args.dfc, "extra_args": dfc_extra},
                       "open3d_voxel_override": args.voxel, "warnings": warnings,
                       "report_markdown": text, "runs": [asdict(r) for r in runs]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
