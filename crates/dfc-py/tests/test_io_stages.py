"""Reading and writing clouds; the stages one by one; bring-your-own features and
correspondences."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import dfc
from conftest import SOURCE_PLY, TARGET_PLY, pose_error


def test_read_ply_and_read_cloud_agree(source):
    assert source.shape == (19082, 3) or source.shape[1] == 3
    assert source.dtype == np.float32 and source.flags.c_contiguous
    np.testing.assert_array_equal(dfc.read_cloud(str(SOURCE_PLY)), source)
    assert np.isfinite(source).all()


def test_write_then_read_is_exact(tmp_path, source):
    out = tmp_path / "copy.ply"
    dfc.write_ply(out, source)
    np.testing.assert_array_equal(dfc.read_ply(out), source)
    normals = dfc.estimate_normals(source, radius_m=0.1)
    dfc.write_ply(str(out), source.astype(np.float64), normals=normals)
    np.testing.assert_array_equal(dfc.read_cloud(out), source)


def test_other_formats(tmp_path):
    pts = np.arange(30, dtype=np.float32).reshape(10, 3) / 7
    np.save(tmp_path / "a.npy", pts)
    np.testing.assert_array_equal(dfc.read_cloud(tmp_path / "a.npy"), pts)
    np.savetxt(tmp_path / "a.xyz", pts.astype(np.float64), fmt="%.9g")
    np.testing.assert_allclose(dfc.read_cloud(tmp_path / "a.xyz"), pts, rtol=1e-6)


def test_voxel_down(source):
    down = dfc.voxel_down(source, 0.05)
    assert down.dtype == np.float32 and down.shape[1] == 3
    assert 1000 < len(down) < len(source)
    # One point per occupied voxel: no two output points share a voxel... of the same grid.
    lo = source.min(axis=0).astype(np.float64)
    keys = np.floor((down - lo) / 0.05).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == len(down)
    np.testing.assert_array_equal(dfc.voxel_down(source[::-1].copy(), 0.05), down)  # order-independent


def test_normals_are_unit_and_orientation_options():
    rng = np.random.default_rng(1)
    plane = np.c_[rng.random((500, 2)), np.zeros(500)]
    n = dfc.estimate_normals(plane, radius_m=0.2)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0, atol=1e-5)
    up = dfc.estimate_normals(plane, radius_m=0.2, orientation=(0.5, 0.5, 10.0))
    assert (up[:, 2] > 0).all()
    down = dfc.estimate_normals(plane, radius_m=0.2, orientation=[0.5, 0.5, -10.0])
    assert (down[:, 2] < 0).all()
    raw = dfc.estimate_normals(plane, radius_m=0.2, orientation="none", max_neighbors=10)
    np.testing.assert_allclose(np.abs(raw[:, 2]), 1.0, atol=1e-5)


def test_fpfh_is_invariant_under_rigid_motion(source):
    pts = dfc.voxel_down(source, 0.05)
    f = dfc.fpfh(pts, radius_m=0.25)
    assert f.shape == (len(pts), 33) and f.dtype == np.float32
    block = f[:, :11].sum(axis=1)
    np.testing.assert_allclose(block[block > 0], 200.0, rtol=1e-4)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = pts.astype(np.float64) @ rot.T + [1.0, -2.0, 0.5]
    diff = np.abs(dfc.fpfh(moved, radius_m=0.25) - f)
    # float32 rounding of the moved points flips a few angles across a bin edge; nothing more.
    assert (diff < 0.5).mean() > 0.999 and diff.mean() < 1e-3, diff.max()
    given = dfc.fpfh(pts, radius_m=0.25, normals=dfc.estimate_normals(pts, radius_m=0.1))
    np.testing.assert_array_equal(given, f)


def test_match_features_identity_and_padding():
    rng = np.random.default_rng(2)
    feats = rng.random((300, 32))
    pairs = dfc.match_features(feats, feats, mutual=True)
    assert pairs.shape == (300, 2) and pairs.dtype == np.int64
    np.testing.assert_array_equal(pairs[:, 0], pairs[:, 1])
    capped = dfc.match_features(feats, feats[::-1], max_correspondences=50, seed=4)
    assert capped.shape == (50, 2)
    np.testing.assert_array_equal(capped[:, 1], 299 - capped[:, 0])
    np.testing.assert_array_equal(capped, dfc.match_features(feats, feats[::-1], max_correspondences=50, seed=4))


def test_bring_your_own_pipeline_registers_the_demo_pair(source, target, gt):
    # The stages one by one, then the solver on our own correspondences: as the indoor preset.
    voxel = 0.05
    s, t = dfc.voxel_down(source, voxel), dfc.voxel_down(target, voxel)
    fs, ft = dfc.fpfh(s, radius_m=5 * voxel), dfc.fpfh(t, radius_m=5 * voxel)
    pairs = dfc.match_features(fs, ft)
    r = dfc.register_correspondences(s[pairs[:, 0]], t[pairs[:, 1]], inlier_threshold_m=2 * voxel)
    assert r.verified, r.reason
    re, te = pose_error(r.target_from_source, gt)
    assert re < 5.0 and te < 0.15, (re, te)
    # ... and equals the full pipeline's solver stage on the same correspondences.
    full = dfc.register(source, target, preset="indoor")
    np.testing.assert_array_equal(full.correspondence_indices, pairs)
    np.testing.assert_array_equal(r.target_from_source, full.solver_target_from_source)
    assert r.num_inliers == full.num_inliers


def test_register_correspondences_recovers_a_known_transform():
    rng = np.random.default_rng(3)
    src = rng.uniform(-2, 2, (400, 3))
    angle = 0.9
    c, s = np.cos(angle), np.sin(angle)
    truth = np.eye(4)
    truth[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    truth[:3, 3] = [0.3, -1.0, 2.0]
    tgt = src @ truth[:3, :3].T + truth[:3, 3]
    outliers = rng.random(400) < 0.7
    tgt[outliers] = rng.uniform(-3, 3, (int(outliers.sum()), 3))
    for method in ("geometric", "ransac"):
        r = dfc.register_correspondences(src, tgt, inlier_threshold_m=0.05, method=method)
        assert r.verified and r.method == method
        re, te = pose_error(r.target_from_source, truth)
        assert re < 0.1 and te < 0.01, (method, re, te)
        assert (r.inlier_mask == ~outliers).mean() > 0.99
        assert r.num_correspondences == 400 and np.isnan(r.fitness) and r.icp_iterations == 0
    registrar = dfc.Registrar(dfc.Config(preset="indoor"))  # tau 0.10 from the preset
    r2 = registrar.register_correspondences(src, tgt)
    assert r2.inlier_threshold_m == pytest.approx(0.10) and r2.verified


def test_too_few_correspondences_is_a_result_not_an_error():
    r = dfc.register_correspondences(np.zeros((2, 3)), np.ones((2, 3)), inlier_threshold_m=0.1)
    assert not r.verified and "at least 3" in (r.reason or "")
    np.testing.assert_array_equal(r.target_from_source, np.eye(4))


def test_stage_defaults_are_the_pipeline_defaults():
    # The per-stage functions default to what the whole pipeline uses (dfc-core's FeatureConfig).
    f = dfc.Config().to_dict()["features"]
    normals = inspect.signature(dfc.estimate_normals).parameters
    fpfh = inspect.signature(dfc.fpfh).parameters
    assert normals["max_neighbors"].default == f["normal_max_neighbors"]
    assert fpfh["max_neighbors"].default == f["fpfh_max_neighbors"]
    assert fpfh["normal_max_neighbors"].default == f["normal_max_neighbors"]
    # Without normals, FPFH estimates them at 0.4 x its radius: the pipeline's 2 / 5 voxels.
    assert f["normal_radius_voxels"] / f["fpfh_radius_voxels"] == pytest.approx(0.4)
