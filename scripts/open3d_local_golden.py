#!/usr/bin/env python3
"""Open3D's numbers for local registration on the demo pair, the golden file that
`tests/local_registration.rs` checks dfc's `evaluate` and `refine` against without Open3D.

    python scripts/open3d_local_golden.py        # needs open3d (pip install open3d-cpu==0.20.0)

Writes, under tests/data/local_registration/:
- `init_5deg_20cm.txt`: the ground truth of tests/data/demo perturbed by 5 degrees (about the axis
  (1, 2, 3)) and 20 cm (along (2, -1, 1)): `Delta @ gt` with `Delta` rotating about the point
  `gt[:3, 3]`, so that RE = 5 deg and TE = 0.2 m exactly; printed with 17 digits.
- `open3d.json`: `evaluate_registration` and `get_information_matrix_from_point_clouds` of the
  ground truth and of that perturbed pose at three thresholds, and `registration_icp`
  (point-to-point, point-to-plane with target normals from 20 nearest neighbours) and
  `registration_generalized_icp` (epsilon 1e-3) from the perturbed pose at 0.2 m, 30 iterations.

Run from the repository root; rerunning gives the same file (Open3D's numbers are deterministic
for these calls).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import open3d as o3d

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "tests" / "data" / "demo"
OUT = REPO / "tests" / "data" / "local_registration"
THRESHOLDS_M = [0.025, 0.05, 0.1]
REFINE_THRESHOLD_M = 0.2
MAX_ITERATIONS = 30


def perturbed(gt: np.ndarray) -> np.ndarray:
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    angle = math.radians(5.0)
    r = np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)
    v = 0.2 * np.array([2.0, -1.0, 1.0]) / math.sqrt(6.0)
    c = gt[:3, 3]
    delta = np.eye(4)
    delta[:3, :3] = r
    delta[:3, 3] = c - r @ c + v
    return delta @ gt


def rows(m: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in m]


def main() -> None:
    reg = o3d.pipelines.registration
    source = o3d.io.read_point_cloud(str(DEMO / "cloud_bin_1.ply"))
    target = o3d.io.read_point_cloud(str(DEMO / "cloud_bin_0.ply"))
    gt = np.loadtxt(DEMO / "gt.txt").reshape(4, 4)
    OUT.mkdir(parents=True, exist_ok=True)
    init_path = OUT / "init_5deg_20cm.txt"
    np.savetxt(init_path, perturbed(gt), fmt="%.17g")
    init = np.loadtxt(init_path).reshape(4, 4)  # exactly the numbers dfc reads

    evaluations = []
    for name, t in [("gt", gt), ("init_5deg_20cm", init)]:
        for thr in THRESHOLDS_M:
            e = reg.evaluate_registration(source, target, thr, t)
            info = reg.get_information_matrix_from_point_clouds(source, target, thr, t)
            evaluations.append({
                "transform": name,
                "threshold_m": thr,
                "fitness": e.fitness,
                "inlier_rmse_m": e.inlier_rmse,
                "num_correspondences": len(e.correspondence_set),
                "information_matrix": rows(np.asarray(info)),
            })

    target.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    criteria = reg.ICPConvergenceCriteria(max_iteration=MAX_ITERATIONS)
    refinements = []
    for method, run in [
        ("point_to_point", lambda: reg.registration_icp(
            source, target, REFINE_THRESHOLD_M, init, reg.TransformationEstimationPointToPoint(), criteria)),
        ("point_to_plane", lambda: reg.registration_icp(
            source, target, REFINE_THRESHOLD_M, init, reg.TransformationEstimationPointToPlane(), criteria)),
        ("gicp", lambda: reg.registration_generalized_icp(
            source, target, REFINE_THRESHOLD_M, init,
            reg.TransformationEstimationForGeneralizedICP(epsilon=1e-3), criteria)),
    ]:
        r = run()
        refinements.append({
            "method": method,
            "threshold_m": REFINE_THRESHOLD_M,
            "max_iterations": MAX_ITERATIONS,
            "target_from_source": rows(np.asarray(r.transformation)),
            "fitness": r.fitness,
            "inlier_rmse_m": r.inlier_rmse,
        })

    golden = {
        "open3d_version": o3d.__version__,
        "source": "tests/data/demo/cloud_bin_1.ply",
        "target": "tests/data/demo/cloud_bin_0.ply",
        "gt": "tests/data/demo/gt.txt",
        "init_5deg_20cm": "tests/data/local_registration/init_5deg_20cm.txt",
        "evaluations": evaluations,
        "refinements": refinements,
    }
    (OUT / "open3d.json").write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {OUT / 'open3d.json'} and {init_path}")


if __name__ == "__main__":
    main()
