"""Open3D and TEASER++ users' arrays: a point cloud object read through its `points` (as Open3D's
`np.asarray(pcd.points)`, without importing open3d), and a transpose hint for (3, N) points and
(33, N) features (an Open3D `Feature.data`)."""

from __future__ import annotations

import numpy as np
import pytest

import dfc

RNG = np.random.default_rng(0)
GOOD = RNG.random((200, 3))


class PointCloud:
    """A stand-in for `open3d.geometry.PointCloud`: numpy sees it as one opaque object, its
    `points` converts with `np.asarray` (Open3D's is a Vector3dVector, a float64 buffer)."""

    def __init__(self, points) -> None:
        self.points = points


class Feature:
    """A stand-in for `open3d.pipelines.registration.Feature`: `data` is (33, N), one column per
    point."""

    def __init__(self, data) -> None:
        self.data = data


class TriangleMesh:
    """An object with no array view and no `points` (Open3D's mesh has `vertices`)."""


@pytest.mark.parametrize("wrap", [np.asarray, lambda p: p.astype(np.float64).tolist()])
def test_a_point_cloud_object_registers_as_its_points(source, target, wrap):
    expected = dfc.register(source, target, preset="indoor")
    r = dfc.register(PointCloud(wrap(source)), PointCloud(wrap(target)), preset="indoor")
    np.testing.assert_array_equal(r.target_from_source, expected.target_from_source)
    assert r.num_inliers == expected.num_inliers


def test_stage_functions_take_a_point_cloud_object(source):
    np.testing.assert_array_equal(dfc.voxel_down(PointCloud(source), 0.05), dfc.voxel_down(source, 0.05))


def test_a_point_cloud_object_with_bad_points_names_them():
    with pytest.raises(ValueError, match=r"`source` must be .*, got a PointCloud's `points` with shape \(3, 200\)"):
        dfc.register(PointCloud(GOOD.T), GOOD)
    with pytest.raises(ValueError, match=r"got a PointCloud's `points` with dtype int64"):
        dfc.register(PointCloud(np.zeros((10, 3), np.int64)), GOOD)


def test_an_opaque_object_says_so():
    with pytest.raises(ValueError, match=r"got a TriangleMesh, which numpy does not see as an array and has no `points`"):
        dfc.register(TriangleMesh(), GOOD)
    with pytest.raises(ValueError, match=r"`source_features` .*got a TriangleMesh, .* has no `data`"):
        dfc.match_features(TriangleMesh(), np.zeros((5, 33)))


def test_a_feature_object_is_read_through_its_data_transposed():
    data = RNG.random((33, 100)).astype(np.float32)
    expected = dfc.match_features(data.T, data.T, mutual=True)
    np.testing.assert_array_equal(dfc.match_features(Feature(data), Feature(data), mutual=True), expected)
    with pytest.raises(ValueError, match=r"got a Feature's `data`, transposed, with shape \(100, 40\)"):
        dfc.match_features(Feature(np.zeros((40, 100))), data.T)


@pytest.mark.parametrize("call", [
    lambda bad: dfc.register(bad, GOOD),
    lambda bad: dfc.register(GOOD, bad),
    lambda bad: dfc.voxel_down(bad, 0.1),
    lambda bad: dfc.register_correspondences(bad, GOOD, inlier_threshold_m=0.1),
])
def test_teaser_3_by_n_points_get_a_transpose_hint(call):
    with pytest.raises(ValueError, match=r"shape \(3, 200\) .*did you mean to transpose it \(`arr.T`\)\?"):
        call(GOOD.T)


def test_open3d_feature_data_gets_a_transpose_hint():
    feature_data = RNG.random((33, 100)).astype(np.float32)  # Open3D: Feature.data is (33, N)
    with pytest.raises(ValueError, match=r"`source_features` .*shape \(33, 100\) .*did you mean to transpose it"):
        dfc.match_features(feature_data, feature_data.T)
    # Transposed, it is what match_features takes.
    assert dfc.match_features(feature_data.T, feature_data.T).shape[1] == 2


@pytest.mark.parametrize("shape", [(10, 2), (10, 4), (2, 10), (3, 3, 1)])
def test_no_hint_where_the_transpose_would_not_help(shape):
    with pytest.raises(ValueError) as info:
        dfc.register(np.zeros(shape), GOOD)
    assert "transpose" not in str(info.value)
