"""Open3D objects straight into dfc, through their numpy views (dfc never imports open3d).

    pip install open3d dfc-registration
    python examples/open3d_interop.py [SOURCE.ply TARGET.ply [GT.txt]]

Without arguments it registers the repository's demo pair (tests/data/demo) against its ground
truth. Three steps, each printed:

1. Open3D reads and downsamples the clouds; its ``PointCloud`` objects go to ``dfc.register`` as
   they are (dfc reads ``np.asarray(pcd.points)``).
2. Open3D computes FPFH; its ``Feature`` objects (``data`` is (33, N)) go to
   ``dfc.match_features``, and the matched points to ``dfc.register_correspondences``: Open3D's
   features, dfc's solver.
3. Open3D's ``evaluate_registration`` measures dfc's answer on Open3D's clouds.

Exit code 0 when both answers are verified, 1 otherwise (as the ``dfc`` program).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import open3d as o3d

import dfc

DEMO = Path(__file__).resolve().parents[1] / "tests" / "data" / "demo"
VOXEL_M = 0.05  # the indoor preset's voxel; its inlier threshold is 0.10 m


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Rotation error (degrees) and translation error (metres), the 3DMatch convention."""
    cos = (np.trace(estimate[:3, :3].T @ truth[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos)))), float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]))


def report(label: str, result: dfc.Registration, truth: np.ndarray | None) -> None:
    line = f"{label}: verified={result.verified} inliers={result.num_inliers}/{result.num_correspondences}"
    if truth is not None:
        re_deg, te_m = pose_error(result.target_from_source, truth)
        line += f" re_deg={re_deg:.3f} te_m={te_m:.4f}"
    print(line)


def main(argv: list[str]) -> int:
    if argv and len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    source_path, target_path = (Path(a) for a in argv[:2]) if argv else (DEMO / "cloud_bin_1.ply", DEMO / "cloud_bin_0.ply")
    gt_path = Path(argv[2]) if len(argv) == 3 else (None if argv else DEMO / "gt.txt")
    truth = np.loadtxt(gt_path).reshape(4, 4) if gt_path else None

    source = o3d.io.read_point_cloud(str(source_path))
    target = o3d.io.read_point_cloud(str(target_path))
    if source.is_empty() or target.is_empty():
        print(f"open3d read no points from {source_path} or {target_path}", file=sys.stderr)
        return 2

    # 1. Open3D PointClouds, registered by dfc's whole pipeline.
    whole = dfc.register(source, target, preset="indoor")
    report("dfc.register(PointCloud, PointCloud)", whole, truth)

    # 2. Open3D's FPFH features, matched and registered by dfc.
    src_down, tgt_down = source.voxel_down_sample(VOXEL_M), target.voxel_down_sample(VOXEL_M)
    for pcd in (src_down, tgt_down):
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * VOXEL_M, max_nn=30))
    fpfh = [
        o3d.pipelines.registration.compute_fpfh_feature(pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * VOXEL_M, max_nn=100))
        for pcd in (src_down, tgt_down)
    ]
    matches = dfc.match_features(fpfh[0], fpfh[1])  # Feature.data is (33, N): read transposed
    src_points = np.asarray(src_down.points)[matches[:, 0]]
    tgt_points = np.asarray(tgt_down.points)[matches[:, 1]]
    from_features = dfc.register_correspondences(src_points, tgt_points, preset="indoor")
    report("dfc.register_correspondences(Open3D FPFH matches)", from_features, truth)

    # 3. Open3D measures dfc's answer.
    evaluation = o3d.pipelines.registration.evaluate_registration(
        src_down, tgt_down, whole.inlier_threshold_m, whole.target_from_source
    )
    print(f"open3d evaluate_registration: fitness={evaluation.fitness:.3f} inlier_rmse_m={evaluation.inlier_rmse:.4f}")
    print("target_from_source =")
    print(np.array2string(whole.target_from_source, precision=4, suppress_small=True))
    return 0 if whole.verified and from_features.verified else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
