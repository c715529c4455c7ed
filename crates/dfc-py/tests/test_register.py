"""Registration of the demo pair: thresholds, the result object, the CLI parity, reuse."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import dfc
from conftest import REPO, SOURCE_PLY, TARGET_PLY, dfc_cli, pose_error


def test_defaults_register_the_demo_pair_within_thresholds(source, target, gt):
    # The "done when": dfc.register(dfc.read_ply(a), dfc.read_ply(b)).
    r = dfc.register(source, target)
    assert r.verified, r.reason
    re, te = pose_error(r.target_from_source, gt)
    assert re < 5.0 and te < 0.10, (re, te)
    assert r.voxel_auto and r.voxel_size_m > 0


@pytest.mark.parametrize("method", ["geometric", "sc2", "ransac", "dfc"])
def test_indoor_preset_every_method(source, target, gt, method):
    r = dfc.register(source, target, preset="indoor", method=method)
    assert r.verified, r.reason
    assert r.method == method
    re, te = pose_error(r.target_from_source, gt)
    assert re < 5.0 and te < 0.10, (re, te)
    assert r.voxel_size_m == 0.05 and not r.voxel_auto
    assert r.inlier_threshold_m == pytest.approx(0.10)
    assert (r.timings["network_ms"] > 0) == (method == "dfc")


def test_dfc_with_an_explicit_model_file(source, target, gt):
    # The shipped model as a file: the same result as the embedded copy.
    model = REPO / "models" / "dfc_indoor.onnx"
    a = dfc.register(source, target, preset="indoor", model=model)
    b = dfc.register(source, target, preset="indoor", method="dfc")
    assert a.method == "dfc"
    np.testing.assert_array_equal(a.target_from_source, b.target_from_source)
    c = dfc.register_correspondences(*a.correspondences, preset="indoor", model=str(model))
    assert c.verified and c.method == "dfc"
    re, te = pose_error(c.target_from_source, gt)
    assert re < 5.0 and te < 0.10, (re, te)


def test_result_fields(indoor):
    r = indoor
    t = r.target_from_source
    assert t.shape == (4, 4) and t.dtype == np.float64
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(r.rotation, t[:3, :3])
    np.testing.assert_array_equal(r.translation, t[:3, 3])
    np.testing.assert_allclose(r.rotation @ r.rotation.T, np.eye(3), atol=1e-9)
    assert r.solver_target_from_source.shape == (4, 4)
    assert 0.5 < r.fitness <= 1.0 and r.rmse_m > 0
    m = r.num_correspondences
    assert r.inlier_mask.shape == (m,) and r.inlier_mask.dtype == np.bool_
    assert int(r.inlier_mask.sum()) == r.num_inliers
    assert r.inlier_ratio == pytest.approx(r.num_inliers / m)
    src, tgt = r.correspondences
    assert src.shape == tgt.shape == (m, 3) and src.dtype == np.float32
    idx = r.correspondence_indices
    assert idx.shape == (m, 2) and idx.dtype == np.int64
    assert idx[:, 0].max() < r.num_source_points and idx[:, 1].max() < r.num_target_points
    # The inliers agree with the solver's transform to within tau.
    s = r.solver_target_from_source
    moved = src[r.inlier_mask] @ s[:3, :3].T + s[:3, 3]
    assert np.linalg.norm(moved - tgt[r.inlier_mask], axis=1).max() < r.inlier_threshold_m
    assert r.reason is None and r.icp_iterations > 0 and r.num_hypotheses > 0
    # A clear answer: sc2 did not need its second, wider search.
    assert r.wide_search is False
    assert set(r.timings) == {
        "downsample_ms", "normals_ms", "features_ms", "matching_ms", "network_ms", "model_load_ms", "solver_ms",
        "refine_ms", "total_ms",
    }
    assert r.timings["total_ms"] >= r.timings["features_ms"] > 0


def test_repr_and_to_dict(indoor):
    text = repr(indoor)
    assert text.startswith("Registration(verified=True") and "method='sc2'" in text
    d = indoor.to_dict()
    json.dumps(d, allow_nan=False)  # plain Python values only, strict JSON
    assert d["schema_version"] == 1
    assert d["target_from_source"] == indoor.target_from_source.tolist()
    assert d["solver_target_from_source"] == indoor.solver_target_from_source.tolist()
    assert d["num_inliers"] == indoor.num_inliers and d["method"] == indoor.method
    assert d["timings_ms"] == {k[:-3]: v for k, v in indoor.timings.items()}


def test_to_dict_without_clouds_has_nulls(indoor):
    r = dfc.register_correspondences(*indoor.correspondences, preset="indoor")
    d = r.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["fitness"] is None and d["rmse_m"] is None and d["voxel_size_m"] is None
    assert math.isnan(r.fitness) and d["num_correspondences"] == indoor.num_correspondences


def test_outputs_are_fresh_arrays(indoor):
    t = indoor.target_from_source
    t[0, 0] = 42.0
    assert indoor.target_from_source[0, 0] != 42.0


def test_refine_and_seed_options(source, target):
    no_icp = dfc.register(source, target, preset="indoor", refine=False)
    assert no_icp.icp_iterations == 0
    np.testing.assert_array_equal(no_icp.target_from_source, no_icp.solver_target_from_source)
    a = dfc.register(source, target, preset="indoor", method="ransac", seed=3)
    b = dfc.register(source, target, preset="indoor", method="ransac", seed=3)
    np.testing.assert_array_equal(a.target_from_source, b.target_from_source)


def test_any_float_array_like_is_accepted(source, target, indoor):
    # float64, Fortran order, a strided view, nested lists: the same points, the same result.
    as64 = dfc.register(source.astype(np.float64), np.asfortranarray(target), preset="indoor")
    np.testing.assert_array_equal(as64.target_from_source, indoor.target_from_source)
    padded = np.zeros((len(source), 6), np.float32)
    padded[:, ::2] = source
    strided = dfc.register(padded[:, ::2], target.tolist(), preset="indoor")
    np.testing.assert_array_equal(strided.target_from_source, indoor.target_from_source)


def test_registrar_equals_register_and_is_reusable(source, target, indoor):
    registrar = dfc.Registrar(dfc.Config(preset="indoor"))
    assert "voxel_size_m=0.05" in repr(registrar)
    assert registrar.config == dfc.Config(preset="indoor")
    for _ in range(2):
        r = registrar.register(source, target)
        np.testing.assert_array_equal(r.target_from_source, indoor.target_from_source)
        same = {k: v for k, v in r.to_dict().items() if k != "timings_ms"}
        assert same == {k: v for k, v in indoor.to_dict().items() if k != "timings_ms"}


def test_swapping_source_and_target_inverts(source, target, indoor):
    back = dfc.register(target, source, preset="indoor")
    assert back.verified
    np.testing.assert_allclose(back.target_from_source @ indoor.target_from_source, np.eye(4), atol=2e-2)


@pytest.mark.parametrize(
    "flags, kwargs",
    [
        (["--preset", "indoor"], {"preset": "indoor"}),
        (["--preset", "indoor", "--method", "ransac", "--seed", "7"], {"preset": "indoor", "method": "ransac", "seed": 7}),
        (["--voxel-size-m", "0.04", "--no-refine"], {"voxel_size_m": 0.04, "refine": False}),
        ([], {}),
    ],
)
def test_equals_the_cli(source, target, flags, kwargs):
    exe = dfc_cli()
    if exe is None or not exe.exists():
        pytest.skip("the dfc CLI is not built: run `cargo build --release -p dfc-cli` or set DFC_CLI")
    # The CLI and the wheel share one default method (sc2).
    out = subprocess.run(
        [str(exe), "--json", "register", str(SOURCE_PLY), str(TARGET_PLY), *flags],
        capture_output=True, text=True, check=False,
    )
    assert out.returncode in (0, 1), out.stderr
    line = json.loads(out.stdout)
    assert line["type"] == "registration"
    cli = line["data"]
    r = dfc.register(source, target, **kwargs)
    # The pipeline is deterministic: the same settings give bit-identical matrices.
    np.testing.assert_array_equal(np.array(cli["target_from_source"]), r.target_from_source)
    for key in ("verified", "method", "num_correspondences", "num_inliers", "voxel_size_m", "voxel_auto",
                "inlier_threshold_m", "num_source_points", "num_target_points", "icp_iterations"):
        assert cli[key] == getattr(r, key), key
    assert cli["fitness"] == r.fitness and cli["rmse_m"] == r.rmse_m


def test_inlier_threshold_m_overrides_the_preset(source, target, gt):
    r = dfc.register(source, target, preset="indoor", inlier_threshold_m=0.075)
    assert r.inlier_threshold_m == pytest.approx(0.075)
    assert r.verified, r.reason
    re, te = pose_error(r.target_from_source, gt)
    assert re < 5.0 and te < 0.10, (re, te)
    # The same as the option in a Config.
    same = dfc.Registrar(dfc.Config(preset="indoor", inlier_threshold_m=0.075)).register(source, target)
    np.testing.assert_array_equal(r.target_from_source, same.target_from_source)


@pytest.mark.parametrize("threads", [1, 3])
def test_threads_give_the_same_result_as_the_default(source, target, indoor, threads):
    r = dfc.register(source, target, preset="indoor", threads=threads)
    np.testing.assert_array_equal(r.target_from_source, indoor.target_from_source)
    assert r.num_inliers == indoor.num_inliers


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_threads_sizes_the_worker_pool(source, target):
    dfc.register(source, target, preset="indoor", threads=3)
    names = {(task / "comm").read_text().strip() for task in Path("/proc/self/task").iterdir()}
    assert {n for n in names if n.endswith("/3")} == {"dfc-0/3", "dfc-1/3", "dfc-2/3"}


@pytest.mark.parametrize(
    "kwargs, expect",
    [
        ({"threads": 0}, r"`threads` must be at least 1, got 0"),
        ({"threads": -2}, r"`threads` must be at least 1, got -2"),
        ({"inlier_threshold_m": 0.0}, r"`inlier_threshold_m` must be a positive number"),
        ({"inlier_threshold_m": float("nan")}, r"`inlier_threshold_m` must be a positive number"),
    ],
)
def test_bad_threads_or_inlier_threshold(source, target, kwargs, expect):
    with pytest.raises(ValueError, match=expect):
        dfc.register(source, target, **kwargs)


def test_survey_coordinates_in_float64_register_as_near_zero(source, target, gt):
    # The demo pair moved to UTM-like coordinates (float64, as survey tools and Open3D hold them).
    by = np.array([500_000.0, 5_000_000.0, 100.0])
    near = dfc.register(source, target, preset="indoor")
    far = dfc.register(source.astype(np.float64) + by, target.astype(np.float64) + by, preset="indoor")
    assert near.origin_m == (0.0, 0.0, 0.0) and far.verified
    assert all(abs(o - b) < 10.0 for o, b in zip(far.origin_m, by))
    # The same motion, in the moved frame: rotation equal, and every point where the truth puts it.
    shift = np.eye(4)
    shift[:3, 3] = by
    truth_far = shift @ gt @ np.linalg.inv(shift)
    pts = source.astype(np.float64) + by
    moved = pts @ far.target_from_source[:3, :3].T + far.target_from_source[:3, 3]
    want = pts @ truth_far[:3, :3].T + truth_far[:3, 3]
    assert np.linalg.norm(moved - want, axis=1).max() < 0.05
    assert far.to_dict()["origin_m"] == list(far.origin_m)


def test_survey_coordinates_survive_write_and_read(tmp_path, source):
    far = source.astype(np.float64) + np.array([500_000.25, 5_000_000.5, 100.125])
    path = tmp_path / "far.ply"
    dfc.write_ply(path, far)
    back = dfc.read_ply(path)
    assert back.dtype == np.float64
    np.testing.assert_allclose(back, far, rtol=0, atol=1e-4)
    # Near zero, float32 as before.
    dfc.write_ply(tmp_path / "near.ply", source)
    assert dfc.read_ply(tmp_path / "near.ply").dtype == np.float32


def test_equality_compares_results_not_timings(source, target, indoor):
    again = dfc.register(source, target, preset="indoor")
    assert again == indoor  # another run: other timings, the same result
    other = dfc.register(source, target, preset="indoor", refine=False)
    assert other != indoor
    # Without clouds fitness is NaN; a result still equals itself and its twin.
    a = dfc.register_correspondences(*indoor.correspondences, preset="indoor")
    b = dfc.register_correspondences(*indoor.correspondences, preset="indoor")
    assert a == a and a == b
