"""The committed parity golden file agrees with the committed ONNX model run by onnxruntime,
with deep feature matching (this file's reference) run on the ORT outputs: what the Rust parity
test does, with Rust's solver in place of dfm.py."""

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from dfc_train.dfm import DfmParams, dfm
from dfc_train.export import sha256

GOLDEN = Path(__file__).resolve().parents[2] / "golden"


def check_golden(npz: Path, onnx_dir: Path) -> dict:
    g = np.load(npz)
    meta = json.loads(str(g["meta"]))
    model = onnx_dir / meta["onnx"]
    assert sha256(model) == meta["onnx_sha256"], "the golden file was made with another model"
    s = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    f, c = s.run(["features", "confidence"], {"correspondences": g["corr"][None],
                                                "tau_m": np.array([g["tau"]], np.float32)})
    err = {"confidence": float(np.abs(c[0] - g["confidence"]).max()),
           "features": float(np.abs(f[0] - g["features"]).max())}
    p = DfmParams(num_seeds=meta["num_seeds"], k=meta["k"], sigma=meta["sigma"], weights=meta["weights"],
                  power_iterations=meta["power_iterations"], power_tol=meta["power_tol"])
    out = dfm(torch.from_numpy(g["corr"]), torch.from_numpy(f[0]), torch.from_numpy(c[0]), float(g["tau"]), p)
    tf = np.zeros_like(g["transforms"])
    tf[:, :3, :3], tf[:, :3, 3], tf[:, 3, 3] = out["R"].numpy(), out["t"].numpy(), 1.0
    err["seeds_equal"] = bool((out["seeds"].numpy() == g["seeds"]).all())
    err["local_equal"] = bool((out["local"].numpy() == g["local"]).all())
    err["transforms"] = float(np.abs(tf - g["transforms"]).max())
    err["final"] = float(np.abs(out["target_from_source"].numpy() - g["target_from_source"]).max())
    err["best_equal"] = int(out["best"]) == int(g["best"])
    return err


@pytest.mark.skipif(not (GOLDEN / "dfc_parity_n500.npz").exists(), reason="no golden file yet")
def test_committed_golden_matches_onnxruntime():
    err = check_golden(GOLDEN / "dfc_parity_n500.npz", GOLDEN)
    assert err["confidence"] < 1e-4 and err["features"] < 1e-4, err
    assert err["seeds_equal"] and err["local_equal"] and err["best_equal"], err
    assert err["transforms"] < 1e-5 and err["final"] < 1e-5, err


@pytest.mark.skipif(not (GOLDEN / "parity_model_knn_input.onnx").exists(), reason="no knn-input model")
def test_knn_input_variant_matches_golden_with_its_graph():
    g = np.load(GOLDEN / "dfc_parity_n500.npz")
    s = ort.InferenceSession(str(GOLDEN / "parity_model_knn_input.onnx"), providers=["CPUExecutionProvider"])
    f, c = s.run(["features", "confidence"], {"correspondences": g["corr"][None],
                                                "tau_m": np.array([g["tau"]], np.float32),
                                                "knn_index": g["knn_index"][None]})
    assert np.abs(c[0] - g["confidence"]).max() < 1e-4
    assert np.abs(f[0] - g["features"]).max() < 1e-4


def test_knn_of_raw_metres_equals_knn_of_normalised():
    # Why Rust may build the graph on raw (x, y) in metres: per-side centring and one common
    # scale do not change the order of 6-D distances.
    g = np.load(GOLDEN / "dfc_parity_n500.npz") if (GOLDEN / "dfc_parity_n500.npz").exists() else None
    if g is None:
        pytest.skip("no golden file yet")
    m = g["corr"].astype(np.float64)
    d = ((m[:, None] - m[None]) ** 2).sum(-1)
    k = g["knn_index"].shape[1]
    ref = np.argsort(d, axis=1, kind="stable")[:, :k]
    assert (ref == g["knn_index"]).all()


MODELS = GOLDEN.parent


@pytest.mark.skipif(not (GOLDEN / "dfc_indoor_n500.npz").exists(), reason="no shipped model yet")
def test_shipped_indoor_model_matches_its_golden():
    from dfc_train.network import compatibility_degree
    g = np.load(GOLDEN / "dfc_indoor_n500.npz")
    meta = json.loads(str(g["meta"]))
    model = MODELS / meta["onnx"]
    assert sha256(model) == meta["onnx_sha256"], "the golden file was made with another model"
    s = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    corr = torch.from_numpy(g["corr"])[None]
    tau = torch.tensor([float(g["tau"])])
    f, c = s.run(["features", "confidence"], {
        "correspondences": g["corr"][None], "tau_m": np.array([g["tau"]], np.float32),
        "knn_index": g["knn_index"][None], "degree": compatibility_degree(corr, tau).numpy()})
    assert np.abs(c[0] - g["confidence"]).max() < 1e-4
    assert np.abs(f[0] - g["features"]).max() < 1e-4
