"""dfc.register_multiway on the committed redkitchen4 sequence (3DMatch redkitchen fragments 0, 1,
4 and 10): the trajectory against ground truth, the result's shape and types, pickling, parity
with `dfc multiway --json`, the GIL released, and bad input."""

from __future__ import annotations

import json
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pytest

import dfc

from conftest import REPO, dfc_cli, ticks_during

SEQUENCE = REPO / "tests" / "data" / "multiway" / "redkitchen4" / "sequence.tsv"


def read_sequence(path: Path) -> tuple[list[str], list[Path], np.ndarray]:
    """The names, cloud paths and (K, 4, 4) true poses of a sequence.tsv file (header
    `name cloud world_from_fragment`, paths relative to the file, 16 row-major numbers)."""
    lines = path.read_text().splitlines()
    assert lines[0].split("\t") == ["name", "cloud", "world_from_fragment"]
    rows = [line.split("\t") for line in lines[1:] if line.strip()]
    names = [r[0] for r in rows]
    clouds = [path.parent / r[1] for r in rows]
    poses = np.array([[float(v) for v in r[2].split()] for r in rows]).reshape(-1, 4, 4)
    return names, clouds, poses


def ate_m(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMS distance between the estimated and true fragment origins after the best rigid
    alignment of the first onto the second (Kabsch)."""
    p, q = estimate[:, :3, 3], truth[:, :3, 3]
    pc, qc = p - p.mean(axis=0), q - q.mean(axis=0)
    u, _, vt = np.linalg.svd(pc.T @ qc)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    residual = pc @ rotation.T - qc
    return float(np.sqrt((residual**2).sum(axis=1).mean()))


@pytest.fixture(scope="module")
def sequence() -> tuple[list[str], list[np.ndarray], np.ndarray]:
    names, paths, truth = read_sequence(SEQUENCE)
    return names, [dfc.read_cloud(p) for p in paths], truth


@pytest.fixture(scope="module")
def result(sequence) -> dfc.Multiway:
    names, clouds, _ = sequence
    return dfc.register_multiway(clouds, names=names, preset="indoor")


def test_ate_metric_ignores_the_world_frame_and_sees_a_displaced_fragment():
    rng = np.random.default_rng(0)
    truth = np.tile(np.eye(4), (5, 1, 1))
    truth[:, :3, 3] = rng.normal(size=(5, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    g = np.eye(4)
    g[:3, :3] = q * np.sign(np.linalg.det(q))
    g[:3, 3] = [10.0, -5.0, 2.0]
    assert ate_m(g @ truth, truth) < 1e-9
    off = truth.copy()
    off[2, 0, 3] += 0.1
    assert 0.01 < ate_m(off, truth) < 0.1


def test_redkitchen4_trajectory_within_centimetres(sequence, result):
    _, clouds, truth = sequence
    assert result.registered == [True] * len(clouds)
    assert result.guessed == [False] * len(clouds)
    poses = result.world_from_fragment
    assert poses.shape == (len(clouds), 4, 4) and poses.dtype == np.float64
    np.testing.assert_array_equal(poses[0], np.eye(4))
    np.testing.assert_allclose(poses[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (len(clouds), 1)))
    assert ate_m(poses, truth) < 0.025
    assert sum(e["status"] == "kept" for e in result.edges) >= 3


def test_result_fields(sequence, result):
    names, clouds, _ = sequence
    k = len(clouds)
    assert result.names == names
    assert len(result.edges) == k * (k - 1) // 2
    for e in result.edges:
        assert set(e) == {"target", "source", "verified", "reason", "num_inliers", "fitness", "status", "weight",
                          "target_from_source"}
        assert isinstance(e["target"], int) and isinstance(e["source"], int) and e["target"] < e["source"]
        assert e["status"] in ("unverified", "inconsistent", "pruned", "kept")
        assert (e["reason"] is None) == e["verified"]
        assert e["status"] != "unverified" or not e["verified"]
        assert (e["weight"] is None) or isinstance(e["weight"], float)
        if e["status"] == "kept":
            assert e["weight"] is not None
        assert e["target_from_source"].shape == (4, 4) and e["target_from_source"].dtype == np.float64
    assert result.inlier_threshold_m > result.voxel_size_m > 0
    assert set(result.timings_ms) == {"describe", "pairwise", "graph", "optimize", "refine", "total"}
    assert result.timings_ms["total"] >= result.timings_ms["pairwise"] > 0
    assert repr(result).startswith(f"Multiway(fragments={k}, registered={k}, pairs={len(result.edges)}")


def test_to_dict_is_json_with_the_cli_fields(result):
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["schema_version"] == 1
    assert [f["name"] for f in d["fragments"]] == result.names
    np.testing.assert_array_equal(np.array([f["world_from_fragment"] for f in d["fragments"]]),
                                  result.world_from_fragment)
    assert [f["registered"] for f in d["fragments"]] == result.registered
    assert [f["guessed"] for f in d["fragments"]] == result.guessed
    assert d["pairs"] == len(d["edges"]) == len(result.edges)
    assert d["kept"] == sum(e["status"] == "kept" for e in result.edges)
    assert d["unregistered"] == []
    assert d["edges"][0]["target"] == result.names[result.edges[0]["target"]]
    assert set(d["timings_ms"]) == {"describe", "pairwise", "graph", "optimize", "refine", "total"}


def test_pickles_exactly(result):
    back = pickle.loads(pickle.dumps(result))
    assert back == result
    np.testing.assert_array_equal(back.world_from_fragment, result.world_from_fragment)
    assert back.to_dict() == result.to_dict()


def test_registrar_method_gives_the_same_result(sequence, result):
    names, clouds, _ = sequence
    r = dfc.Registrar(dfc.Config(preset="indoor")).register_multiway(clouds, names=names)
    np.testing.assert_array_equal(r.world_from_fragment, result.world_from_fragment)
    assert [e["status"] for e in r.edges] == [e["status"] for e in result.edges]


def test_equals_the_cli(result):
    exe = dfc_cli()
    if exe is None or not exe.exists():
        pytest.skip("the dfc CLI is not built: run `cargo build --release -p dfc-cli` or set DFC_CLI")
    out = subprocess.run(
        [str(exe), "--json", "multiway", "--gt", str(SEQUENCE), "--preset", "indoor"],
        capture_output=True, text=True, check=False,
    )
    assert out.returncode in (0, 1), out.stderr
    line = json.loads(out.stdout)
    assert line["type"] == "multiway"
    cli = line["data"]
    d = result.to_dict()
    # The pipeline is deterministic: the same settings give bit-identical poses.
    # The CLI's fragments also name their cloud files; the rest is the same, field for field.
    assert d["fragments"] == [{k: v for k, v in f.items() if k != "cloud"} for f in cli["fragments"]]
    assert d["edges"] == cli["edges"]
    for key in ("schema_version", "pairs", "verified", "inconsistent", "pruned", "kept", "unregistered", "voxel_size_m",
                "inlier_threshold_m", "graph_iterations"):
        assert d[key] == cli[key], key
    assert set(d["timings_ms"]) == set(cli["timings_ms"]) - {"load"}


def test_a_python_thread_keeps_running_during_multiway(sequence):
    _, clouds, _ = sequence
    m, call_s, during = ticks_during(lambda: dfc.register_multiway(clouds[:3], preset="indoor"))
    assert all(m.registered)
    # With the GIL held for the whole call the counter would be frozen.
    assert call_s > 0.02
    assert during > 10_000, f"{during} ticks in {call_s:.3f} s"


def test_a_fragment_of_another_scene_is_a_value_not_an_error(sequence):
    names, clouds, _ = sequence
    noise = np.random.default_rng(0).uniform(-1.5, 1.5, size=(20_000, 3))
    m = dfc.register_multiway([clouds[0], clouds[1], noise], names=[names[0], names[1], "noise"], preset="indoor")
    assert m.registered == [True, True, False]
    assert not m.guessed[0] and not m.guessed[1]
    assert m.to_dict()["unregistered"] == ["noise"]
    assert all(e["status"] == "unverified" for e in m.edges if e["source"] == 2)
    assert m.world_from_fragment.shape == (3, 4, 4)


def test_default_names_label_the_fragments(sequence):
    _, clouds, _ = sequence
    r = dfc.register_multiway(clouds[:2], preset="indoor")
    assert r.names == ["fragment 0", "fragment 1"]
    assert r.world_from_fragment.shape == (2, 4, 4)


def test_one_cloud_is_a_value_error_naming_the_count(sequence):
    _, clouds, _ = sequence
    with pytest.raises(ValueError, match="at least two clouds, got 1"):
        dfc.register_multiway(clouds[:1])
    with pytest.raises(ValueError, match="at least two clouds, got 0"):
        dfc.register_multiway([])


def test_malformed_array_names_its_index(sequence):
    _, clouds, _ = sequence
    with pytest.raises(ValueError, match=r"`clouds\[1\]` must be an \(N, 3\) array of floats, got a numpy array with shape \(10, 2\)"):
        dfc.register_multiway([clouds[0], np.zeros((10, 2))])
    with pytest.raises(ValueError, match=r"`clouds\[0\]` .*dtype int64"):
        dfc.Registrar().register_multiway([np.zeros((10, 3), np.int64), clouds[1]])
    bad = clouds[1].copy()
    bad[5, 2] = np.nan
    with pytest.raises(ValueError, match=r"`clouds\[1\]` row 5 is .*finite"):
        dfc.register_multiway([clouds[0], bad])


@pytest.mark.parametrize("clouds", [None, "clouds.ply", 3])
def test_clouds_must_be_a_sequence(clouds):
    with pytest.raises(ValueError, match="`clouds` must be a sequence of"):
        dfc.register_multiway(clouds)


def test_names_must_match_the_clouds(sequence):
    _, clouds, _ = sequence
    with pytest.raises(ValueError, match="`names` must have one label per cloud: 1 names for 2 clouds"):
        dfc.register_multiway(clouds[:2], names=["a"])


def test_bad_options_are_value_errors(sequence):
    _, clouds, _ = sequence
    with pytest.raises(ValueError, match="unknown preset `underwater`"):
        dfc.register_multiway(clouds[:2], preset="underwater")
    with pytest.raises(ValueError, match="voxel_size_m"):
        dfc.register_multiway(clouds[:2], voxel_size_m=-1.0)
