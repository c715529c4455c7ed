"""Pickling of results, configs and registrars; config round trips through TOML and dict."""

from __future__ import annotations

import copy
import pickle
import numpy as np
import pytest

import dfc


def test_registration_pickles_exactly(indoor):
    back = pickle.loads(pickle.dumps(indoor))
    assert isinstance(back, dfc.Registration)
    assert back == indoor
    np.testing.assert_array_equal(back.target_from_source, indoor.target_from_source)
    np.testing.assert_array_equal(back.inlier_mask, indoor.inlier_mask)
    for a, b in zip(back.correspondences, indoor.correspondences):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.correspondence_indices, indoor.correspondence_indices)
    assert back.to_dict() == indoor.to_dict() and repr(back) == repr(indoor)
    assert copy.deepcopy(indoor) == indoor


def test_config_defaults_are_visible():
    d = dfc.Config().to_dict()
    assert set(d) == {"seed", "preprocess", "features", "matching", "solver", "verify", "refine", "model",
                      "multiway"}
    assert d["preprocess"] == {"voxel_size_m": None, "auto_voxel_target_points": 20000, "min_points": 30}
    assert d["solver"]["method"] == "sc2" and d["solver"]["num_seeds"] == 200 and d["solver"]["k"] == 40
    assert d["verify"] == {
        "inlier_threshold_m": None,
        "min_inliers": 12,
        "max_runner_up_ratio": 0.65,
        "second_opinion": True,
    }
    assert d["refine"]["enabled"] is True
    assert d["multiway"]["prune_weight"] == 0.25 and d["multiway"]["refine_voxel_ratio"] == 0.5
    assert "num_seeds = 200" in dfc.Config().to_toml()
    assert "'num_seeds': 200" in repr(dfc.Config())


def test_config_presets_and_options():
    c = dfc.Config(preset="indoor", method="ransac", seed=9, refine=False)
    assert (c.voxel_size_m, c.inlier_threshold_m, c.method, c.seed, c.refine) == (0.05, 0.10, "ransac", 9, False)
    assert dfc.Config(preset="outdoor").voxel_size_m == 0.30
    assert dfc.Config(preset="object").to_dict()["preprocess"]["auto_voxel_target_points"] == 5000
    assert dfc.Config() == dfc.Config() and dfc.Config() != dfc.Config(seed=1)


@pytest.mark.parametrize("preset", [None, "indoor", "outdoor", "object"])
def test_config_round_trips(preset):
    c = dfc.Config(preset=preset, method="ransac", seed=5, voxel_size_m=0.123456789012345)
    assert dfc.Config.from_toml(c.to_toml()) == c
    assert dfc.Config.from_dict(c.to_dict()) == c
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        pass
    else:
        assert dfc.Config.from_dict(tomllib.loads(c.to_toml())) == c
    assert pickle.loads(pickle.dumps(c)) == c
    assert eval(repr(c), {"dfc": dfc}) == c


def test_config_partial_and_invalid():
    c = dfc.Config.from_dict({"seed": 7, "solver": {"method": "ransac"}})
    assert c.seed == 7 and c.method == "ransac" and c.to_dict()["solver"]["num_seeds"] == 200
    c = dfc.Config.from_toml('seed = 7\n[solver]\nmethod = "ransac"\n')
    assert c.seed == 7 and c.method == "ransac"
    with pytest.raises(ValueError, match="num_seedz"):
        dfc.Config.from_dict({"solver": {"num_seedz": 3}})
    with pytest.raises(ValueError, match="num_seedz"):
        dfc.Config.from_toml("[solver]\nnum_seedz = 3\n")
    with pytest.raises(ValueError, match="voxel_size_m"):
        dfc.Config.from_dict({"preprocess": {"voxel_size_m": -1.0}})
    assert dfc.Config.from_dict({"solver": {"method": "dfc"}}).method == "dfc"
    with pytest.raises(ValueError):
        dfc.Config.from_dict({"solver": {"method": "icp"}})
    with pytest.raises(TypeError):
        dfc.Config.from_dict([("seed", 1)])  # type: ignore[arg-type]


def test_a_dict_edited_config_drives_a_registrar(source, target, indoor):
    d = dfc.Config(preset="indoor").to_dict()
    d["solver"]["method"] = "ransac"
    r = dfc.Registrar(dfc.Config.from_dict(d)).register(source, target)
    assert r.method == "ransac" and r.verified


def test_registrar_pickles(source, target, indoor):
    registrar = pickle.loads(pickle.dumps(dfc.Registrar(dfc.Config(preset="indoor"))))
    assert registrar.config == dfc.Config(preset="indoor")
    np.testing.assert_array_equal(registrar.register(source, target).target_from_source, indoor.target_from_source)
