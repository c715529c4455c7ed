"""`InferenceNet` (the exported row-layout graph) computes what `DfcNet` computes."""

import numpy as np
import onnxruntime as ort
import pytest
import torch

from dfc_train.data import make_fixture_pair
from dfc_train.export import OUTPUT_NAMES, export_onnx
from dfc_train.inference import InferenceNet
from dfc_train.network import DfcNet, NetConfig, compatibility_degree, knn_graph, normalise_pair


def _trained_like(cfg: NetConfig) -> DfcNet:
    """A random network with non-trivial BatchNorm statistics, as after training."""
    torch.manual_seed(1)
    net = DfcNet(cfg)
    net.train()
    with torch.no_grad():
        for s in range(3):
            p = make_fixture_pair(np.random.default_rng(s), n=400)
            net(torch.from_numpy(p.corr)[None], torch.tensor([p.tau]))
    return net.eval()


def _inputs(n: int, k: int, seed: int):
    p = make_fixture_pair(np.random.default_rng(seed), n=n)
    c = torch.from_numpy(p.corr)[None]
    tau = torch.tensor([p.tau], dtype=torch.float32)
    return c, tau, knn_graph(normalise_pair(c, tau), k), compatibility_degree(c, tau)


@pytest.mark.parametrize("edge,degree", [("length", True), ("length", False), ("paper", True), ("paper", False)])
def test_matches_dfcnet(edge, degree):
    net = _trained_like(NetConfig(k=8, stride_axis="graph", edge=edge, degree_input=degree))
    inf = InferenceNet(net).eval()
    c, tau, knn, deg = _inputs(700, 8, 3)
    with torch.no_grad():
        f0, c0, _ = net(c, tau, knn, deg if degree else None)
        f1, c1 = inf(c, tau, knn, deg if degree else None)
    assert f1.shape == f0.shape and c1.shape == c0.shape
    assert (f1 - f0).abs().max() < 1e-5
    assert (c1 - c0).abs().max() < 1e-5


def test_rejects_other_layouts():
    with pytest.raises(ValueError):
        InferenceNet(DfcNet(NetConfig(stride_axis="neighbour")))


def test_exported_rows_match_torch(tmp_path):
    net = _trained_like(NetConfig(k=8, stride_axis="graph", edge="length", degree_input=True))
    path = export_onnx(net, tmp_path / "rows.onnx", knn_input=True)
    s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    ops = {n.op_type for n in __import__("onnx").load(str(path)).graph.node}
    assert "Conv" not in ops and "GatherElements" not in ops and "Expand" not in ops, ops
    for n in (16, 2500):
        c, tau, knn, deg = _inputs(n, 8, n)
        f, conf = s.run(OUTPUT_NAMES, {"correspondences": c.numpy(), "tau_m": tau.numpy(),
                                       "knn_index": knn.numpy(), "degree": deg.numpy()})
        with torch.no_grad():
            tf, tc, _ = net(c, tau, knn, deg)
        assert f.shape == (1, n, 256) and conf.shape == (1, n)
        assert np.abs(conf - tc.numpy()).max() < 1e-5
        assert np.abs(f - tf.numpy()).max() < 1e-5
