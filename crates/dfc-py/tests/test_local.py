"""dfc.refine and dfc.evaluate (local registration) on the demo pair: Open3D's numbers from
tests/data/local_registration/open3d.json (made by scripts/open3d_local_golden.py, Open3D 0.20),
the CLI's JSON, far-from-zero clouds, and bad input."""

from __future__ import annotations

import json
import pickle
import subprocess

import numpy as np
import pytest

import dfc
from conftest import DEMO, REPO, SOURCE_PLY, TARGET_PLY, dfc_cli, pose_error, ticks_during

LOCAL = REPO / "tests" / "data" / "local_registration"
GOLDEN = json.loads((LOCAL / "open3d.json").read_text())
TRANSFORMS = {
    "gt": np.loadtxt(DEMO / "gt.txt").reshape(4, 4),
    "init_5deg_20cm": np.loadtxt(LOCAL / "init_5deg_20cm.txt").reshape(4, 4),
}
INIT = TRANSFORMS["init_5deg_20cm"]


@pytest.mark.parametrize("case", GOLDEN["evaluations"], ids=lambda c: f"{c['transform']}@{c['threshold_m']}")
def test_evaluate_gives_open3d_numbers(source, target, case):
    e = dfc.evaluate(source, target, TRANSFORMS[case["transform"]], case["threshold_m"])
    assert e.num_correspondences == case["num_correspondences"]
    assert abs(e.fitness - case["fitness"]) <= 1e-6
    assert e.inlier_rmse_m == pytest.approx(case["inlier_rmse_m"], rel=1e-9)
    info = e.information_matrix
    assert info.shape == (6, 6) and info.dtype == np.float64
    want = np.array(case["information_matrix"])
    np.testing.assert_allclose(info, want, rtol=0, atol=1e-9 * np.maximum(np.abs(want), 1.0).max())
    assert (e.num_source_points, e.num_target_points) == (len(source), len(target))
    assert e.threshold_m == case["threshold_m"]
    np.testing.assert_array_equal(e.target_from_source, TRANSFORMS[case["transform"]])


def test_evaluate_reads_paths_and_equals_the_arrays(source, target):
    gt = TRANSFORMS["gt"]
    from_arrays = dfc.evaluate(source, target, gt, 0.05)
    from_paths = dfc.evaluate(SOURCE_PLY, str(TARGET_PLY), gt.tolist(), 0.05)
    assert from_paths == from_arrays
    assert "Evaluation(fitness=0.8" in repr(from_arrays)


@pytest.mark.parametrize("case", GOLDEN["refinements"], ids=lambda c: c["method"])
def test_refine_lands_where_open3d_does(source, target, gt, case):
    r = dfc.refine(
        source, target, INIT, method=case["method"], threshold_m=case["threshold_m"],
        max_iterations=case["max_iterations"],
    )
    assert r.method == case["method"]
    theirs = np.array(case["target_from_source"])
    # Compared by where the two poses put the source's points (as tests/local_registration.rs).
    moved = lambda t: source.astype(np.float64) @ t[:3, :3].T + t[:3, 3]  # noqa: E731
    worst = np.linalg.norm(moved(r.target_from_source) - moved(theirs), axis=1).max()
    assert worst < 2e-4, worst
    re, te = pose_error(r.target_from_source, gt)
    assert re < 1.5 and te < 0.05, (re, te)
    assert abs(r.fitness - case["fitness"]) < 5e-4
    assert r.iterations <= case["max_iterations"]


@pytest.mark.parametrize("method", ["point-to-point", "point_to_plane", "gicp"])
def test_refine_converges_from_a_perturbed_truth(source, target, gt, method):
    r = dfc.refine(source, target, INIT, method=method, threshold_m=0.2, max_iterations=200)
    assert r.converged, r
    assert r.method == method.replace("-", "_")
    re, te = pose_error(r.target_from_source, gt)
    assert re < 1.5 and te < 0.05, (re, te)
    assert r.fitness > 0.9
    np.testing.assert_array_equal(r.init_target_from_source, INIT)
    # The refined pose's rotation is a rotation.
    rot = r.target_from_source[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    # Its evaluation is dfc.evaluate's of the refined pose.
    assert r.evaluation == dfc.evaluate(source, target, r.target_from_source, 0.2)


def test_refine_fields_to_dict_and_pickle(source, target):
    r = dfc.refine(source, target, INIT, threshold_m=0.1)
    assert r.method == "point_to_plane" and r.threshold_m == 0.1 and not r.threshold_auto
    assert r.voxel_size_m is None and r.origin_m == (0.0, 0.0, 0.0)
    assert (r.num_source_points, r.num_target_points) == (len(source), len(target))
    assert r.information_matrix.shape == (6, 6)
    assert set(r.timings) == {"downsample_ms", "normals_ms", "refine_ms", "evaluate_ms", "total_ms"}
    d = r.to_dict()
    assert d["schema_version"] == 1
    assert d["target_from_source"] == r.target_from_source.tolist()
    assert d["fitness"] == r.fitness and d["num_correspondences"] == r.num_correspondences
    assert set(d["timings_ms"]) == {"downsample", "normals", "refine", "evaluate", "total"}
    json.dumps(d)
    back = pickle.loads(pickle.dumps(r))
    assert back == r and back.to_dict() == d
    e = r.evaluation
    assert pickle.loads(pickle.dumps(e)) == e
    assert repr(r).startswith(f"Refinement(converged={r.converged}, iterations={r.iterations}, ")


def test_defaults_choose_the_threshold_and_voxel_downsamples(source, target, gt):
    r = dfc.refine(source, target, gt)
    assert r.threshold_auto and 0.01 < r.threshold_m < 0.2
    v = dfc.refine(source, target, INIT, voxel_size_m=0.05)
    assert v.voxel_size_m == 0.05 and v.threshold_m == 0.1 and v.threshold_auto
    assert v.num_source_points < len(source) / 2
    re, te = pose_error(v.target_from_source, gt)
    assert re < 2.0 and te < 0.1, (re, te)


@pytest.mark.parametrize(
    "cli_flags, kwargs",
    [
        (["--method", "gicp", "--threshold-m", "0.2"], {"method": "gicp", "threshold_m": 0.2}),
        (["--voxel-size-m", "0.03", "--max-iterations", "50"], {"voxel_size_m": 0.03, "max_iterations": 50}),
    ],
)
def test_refine_and_evaluate_equal_the_cli(source, target, cli_flags, kwargs):
    exe = dfc_cli()
    if exe is None or not exe.exists():
        pytest.skip("the dfc CLI is not built: run `cargo build --release -p dfc-cli` or set DFC_CLI")
    init = LOCAL / "init_5deg_20cm.txt"
    out = subprocess.run(
        [str(exe), "--json", "refine", str(SOURCE_PLY), str(TARGET_PLY), "--init", str(init), *cli_flags],
        capture_output=True, text=True, check=False,
    )
    assert out.returncode == 0, out.stderr
    cli = json.loads(out.stdout)["data"]
    mine = dfc.refine(SOURCE_PLY, TARGET_PLY, np.loadtxt(init), **kwargs).to_dict()
    # The same fields, the same values (timings aside; the CLI adds its files and `load`).
    for key in ("source", "target", "init"):
        cli.pop(key)
    cli["timings_ms"].pop("load")
    assert set(cli) == set(mine)
    cli.pop("timings_ms"), mine.pop("timings_ms")
    assert cli == mine

    out = subprocess.run(
        [str(exe), "--json", "evaluate", str(SOURCE_PLY), str(TARGET_PLY), "--transform", str(DEMO / "gt.txt"),
         "--threshold-m", "0.05"],
        capture_output=True, text=True, check=False,
    )
    assert out.returncode == 0, out.stderr
    cli = json.loads(out.stdout)["data"]
    for key in ("source", "target", "transform"):
        cli.pop(key)
    assert cli == dfc.evaluate(source, target, TRANSFORMS["gt"], 0.05).to_dict()


def test_far_from_zero_float64_refines_as_near_zero(source, target, gt):
    # The demo pair moved 5000 km out, in float64; the initial pose moved with it.
    by = np.array([500_000.0, 5_000_000.0, 100.0])
    shift = np.eye(4)
    shift[:3, 3] = by
    far = lambda t: shift @ t @ np.linalg.inv(shift)  # noqa: E731
    fs, ft = source.astype(np.float64) + by, target.astype(np.float64) + by
    near = dfc.refine(source, target, INIT, threshold_m=0.2)
    r = dfc.refine(fs, ft, far(INIT), threshold_m=0.2)
    assert r.converged and r.origin_m != (0.0, 0.0, 0.0)
    back = np.linalg.inv(shift) @ r.target_from_source @ shift
    re, te = pose_error(back, near.target_from_source)
    assert re < 1e-4 and te < 1e-3, (re, te)
    assert abs(r.fitness - near.fitness) < 1e-3
    e = dfc.evaluate(fs, ft, far(TRANSFORMS["gt"]), 0.05)
    assert e.num_correspondences == dfc.evaluate(source, target, TRANSFORMS["gt"], 0.05).num_correspondences


def test_refine_releases_the_gil(source, target):
    r, call_s, during = ticks_during(lambda: dfc.refine(source, target, INIT, method="gicp", threshold_m=0.2))
    assert r.converged
    assert call_s > 0.02
    assert during > 10_000, f"{during} ticks in {call_s:.3f} s"


GOOD = np.random.default_rng(0).random((200, 3))


@pytest.mark.parametrize(
    "kwargs, expect",
    [
        ({"method": "icp"}, r"unknown refinement method `icp` \(expected `point_to_point`, `point_to_plane` or `gicp`\)"),
        ({"threshold_m": 0.0}, "`threshold_m` must be a positive number"),
        ({"threshold_m": float("nan")}, "`threshold_m` must be a positive number"),
        ({"voxel_size_m": -1.0}, "`voxel_size_m` must be a positive number"),
        ({"max_iterations": 0}, "`max_iterations` must be from 1 to 10000, got 0"),
        ({"max_iterations": -5}, "`max_iterations` must be from 1 to 10000, got -5"),
        ({"num_neighbors": 2}, "`num_neighbors` must be from 3 to"),
        ({"tolerance_m": -1.0}, "tolerance_m"),
        ({"gicp_epsilon": 0.0}, "gicp_epsilon"),
        ({"threads": 0}, "`threads` must be at least 1"),
    ],
)
def test_refine_bad_options_raise_value_error_naming_them(kwargs, expect):
    with pytest.raises(ValueError, match=expect):
        dfc.refine(GOOD, GOOD, np.eye(4), **kwargs)


@pytest.mark.parametrize(
    "init, expect",
    [
        (np.eye(3), r"`init` must be a 4x4 rigid transform .* with shape \(3, 3\)"),
        (np.zeros(16), r"`init` must be a 4x4 rigid transform .* with shape \(16,\)"),
        ([[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], r"`init` is not a rigid transform"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), r"`init` is not a rigid transform \(its rotation's determinant is -1"),
        (np.full((4, 4), np.nan), r"`init` is not a rigid transform \(a number is not finite"),
        ("identity", r"`init` must be a 4x4 rigid transform"),
    ],
)
def test_refine_bad_init_raises_value_error(init, expect):
    with pytest.raises(ValueError, match=expect):
        dfc.refine(GOOD, GOOD, init)


def test_a_registration_as_the_pose_is_named(source, target, indoor):
    with pytest.raises(ValueError, match=r"give its `\.target_from_source`"):
        dfc.refine(source, target, indoor)
    r = dfc.refine(source, target, indoor.target_from_source)
    assert r.converged


def test_bad_clouds_and_files(tmp_path):
    with pytest.raises(ValueError, match=r"`source` must be an \(N, 3\) array of floats"):
        dfc.evaluate(np.zeros((5, 2)), GOOD, np.eye(4), 0.1)
    with pytest.raises(ValueError, match="no points: target"):
        dfc.evaluate(GOOD, np.zeros((0, 3)), np.eye(4), 0.1)
    with pytest.raises(ValueError, match="`threshold_m` must be a positive number"):
        dfc.evaluate(GOOD, GOOD, np.eye(4), -0.1)
    with pytest.raises(FileNotFoundError) as info:
        dfc.refine(tmp_path / "missing.ply", GOOD, np.eye(4))
    assert info.value.filename == str(tmp_path / "missing.ply")
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"not a ply file at all")
    with pytest.raises(OSError, match="garbage.ply"):
        dfc.evaluate(GOOD, garbage, np.eye(4), 0.1)
    with pytest.raises(OSError, match="unknown.abc"):
        dfc.evaluate(tmp_path / "unknown.abc", GOOD, np.eye(4), 0.1)
