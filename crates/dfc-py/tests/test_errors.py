"""Bad input raises ValueError naming the argument; file problems OSError; an unusable model
ModelError; the rest DfcError."""

from __future__ import annotations

import numpy as np
import pytest

import dfc

GOOD = np.random.default_rng(0).random((200, 3))


@pytest.mark.parametrize(
    "bad, expect",
    [
        (np.zeros((10, 2)), r"`source` must be an \(N, 3\) array of floats, got a numpy array with shape \(10, 2\)"),
        (np.zeros((10, 3, 1)), r"shape \(10, 3, 1\)"),
        (np.zeros(3), r"shape \(3,\)"),
        (np.zeros((10, 3), np.int64), r"`source` .*dtype int64"),
        (np.zeros((10, 3), np.complex128), r"`source` .*dtype complex128"),
        (np.zeros((10, 3), bool), r"`source` .*dtype bool"),
        ([["a", "b", "c"]], r"`source` .*dtype <U1"),
        (None, r"`source` must be an \(N, 3\) array of floats, got None"),
        ([[0.0, 1.0, 2.0], [1.0, 2.0]], r"`source` must be an \(N, 3\) array of floats; numpy cannot convert a list"),
    ],
)
def test_wrong_shape_or_dtype(bad, expect):
    with pytest.raises(ValueError, match=expect):
        dfc.register(bad, GOOD)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_values_name_the_argument_and_row(value):
    pts = GOOD.copy()
    pts[17, 1] = value
    with pytest.raises(ValueError, match=r"`target` row 17 is .*finite"):
        dfc.register(GOOD, pts)


def test_float64_too_large_for_float32():
    pts = GOOD.copy()
    pts[3, 0] = 1e300
    with pytest.raises(ValueError, match=r"`points` row 3 .*too large for float32"):
        dfc.voxel_down(pts, 0.1)


def test_empty_and_too_small_clouds():
    with pytest.raises(ValueError, match="no points: source"):
        dfc.register(np.zeros((0, 3)), GOOD)
    with pytest.raises(ValueError, match="after downsampling"):
        dfc.register(GOOD, GOOD, voxel_size_m=10.0)


@pytest.mark.parametrize(
    "kwargs, exc, expect",
    [
        ({"preset": "underwater"}, ValueError, "unknown preset `underwater`"),
        ({"method": "icp"}, ValueError, "`method` must be 'geometric', 'sc2', 'ransac' or 'dfc', got 'icp'"),
        ({"voxel_size_m": -1.0}, ValueError, "voxel_size_m"),
        ({"voxel_size_m": float("nan")}, ValueError, "voxel_size_m"),
        ({"model": "no/such/model.onnx"}, FileNotFoundError, "no/such/model.onnx"),
        ({"seed": -1}, OverflowError, None),
    ],
)
def test_bad_options(kwargs, exc, expect):
    with pytest.raises(exc, match=expect):
        dfc.register(GOOD, GOOD, **kwargs)


def test_options_are_keyword_only():
    with pytest.raises(TypeError):
        dfc.register(GOOD, GOOD, "indoor")  # type: ignore[misc]


def test_dfc_error_is_an_exception_class():
    assert issubclass(dfc.DfcError, Exception)
    assert not issubclass(dfc.DfcError, (ValueError, OSError))
    assert dfc.DfcError.__module__ == "dfc"


def test_model_and_runtime_errors_are_dfc_errors():
    for cls in (dfc.ModelError, dfc.OnnxRuntimeError):
        assert issubclass(cls, dfc.DfcError)
        assert not issubclass(cls, (ValueError, OSError))
        assert cls.__module__ == "dfc"


def test_a_file_that_is_not_a_model_is_a_model_error(tmp_path):
    bogus = tmp_path / "bogus.onnx"
    bogus.write_bytes(b"not a model")
    with pytest.raises(dfc.ModelError, match="bogus.onnx"):
        dfc.register_correspondences(GOOD, GOOD, inlier_threshold_m=0.1, model=bogus)


def test_missing_file_is_file_not_found(tmp_path):
    missing = tmp_path / "nope.ply"
    for read in (dfc.read_ply, dfc.read_cloud):
        with pytest.raises(FileNotFoundError) as info:
            read(missing)
        assert info.value.filename == str(missing)


def test_malformed_files_are_os_errors(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(OSError, match="bad.ply"):
        dfc.read_ply(bad)
    unknown = tmp_path / "cloud.e57"
    unknown.write_bytes(b"\0" * 16)
    with pytest.raises(OSError, match="unknown point-cloud format"):
        dfc.read_cloud(unknown)
    nan = tmp_path / "nan.xyz"
    nan.write_text("0 0 0\nnan 1 2\n")
    with pytest.raises(OSError, match="nan.xyz"):
        dfc.read_cloud(nan)
    with pytest.raises(OSError):
        dfc.write_ply(tmp_path / "no" / "such" / "dir.ply", GOOD)


def test_register_correspondences_errors():
    with pytest.raises(ValueError, match="inlier_threshold_m"):
        dfc.register_correspondences(GOOD, GOOD)
    with pytest.raises(ValueError, match="same length"):
        dfc.register_correspondences(GOOD, GOOD[:10], inlier_threshold_m=0.1)
    with pytest.raises(ValueError, match="`inlier_threshold_m` must be a positive number"):
        dfc.register_correspondences(GOOD, GOOD, inlier_threshold_m=0.0)
    with pytest.raises(ValueError, match="`source_points`"):
        dfc.register_correspondences(GOOD[:, :2], GOOD, inlier_threshold_m=0.1)
    with pytest.raises(FileNotFoundError, match="x.onnx"):
        dfc.register_correspondences(GOOD, GOOD, inlier_threshold_m=0.1, model="x.onnx")
    with pytest.raises(ValueError, match="`model` is for method 'dfc'"):
        dfc.register_correspondences(GOOD, GOOD, inlier_threshold_m=0.1, method="ransac", model="x.onnx")


def test_stage_argument_errors():
    with pytest.raises(ValueError, match="`radius_m` must be a positive number"):
        dfc.estimate_normals(GOOD, radius_m=0.0)
    with pytest.raises(ValueError, match="`max_neighbors` must be at least 1"):
        dfc.fpfh(GOOD, radius_m=0.1, max_neighbors=0)
    with pytest.raises(ValueError, match="`orientation`"):
        dfc.estimate_normals(GOOD, radius_m=0.1, orientation="outwards")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="`normals` must have one row per point"):
        dfc.fpfh(GOOD, radius_m=0.1, normals=GOOD[:5])
    with pytest.raises(ValueError, match=r"`source_features` must be an \(N, D\) array of floats with 1 <= D <= 33, got a numpy array with shape \(5, 34\)"):
        dfc.match_features(np.zeros((5, 34)), np.zeros((5, 34)))
    with pytest.raises(ValueError, match="`target_features` has no rows"):
        dfc.match_features(np.zeros((5, 8)), np.zeros((0, 8)))
