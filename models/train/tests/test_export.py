import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from dfc_train.data import make_fixture_pair
from dfc_train.export import INPUT_NAMES, OUTPUT_NAMES, export_onnx, write_golden
from dfc_train.network import DfcNet


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(0)
    net = DfcNet()
    # Non-trivial BN statistics, as after training.
    net.train()
    with torch.no_grad():
        for s in range(3):
            p = make_fixture_pair(np.random.default_rng(s), n=400)
            net(torch.from_numpy(p.corr)[None], torch.tensor([p.tau]))
    net.eval()
    path = export_onnx(net, tmp_path_factory.mktemp("onnx") / "dfc.onnx")
    return net, path


def test_onnx_names_single_file(exported):
    _, path = exported
    m = onnx.load(str(path))
    assert [i.name for i in m.graph.input] == INPUT_NAMES
    assert [o.name for o in m.graph.output] == OUTPUT_NAMES
    assert not list(path.parent.glob("*.data"))
    dims = [d.dim_param or d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims[0] == 1 and isinstance(dims[1], str) and dims[2] == 6


@pytest.mark.parametrize("n", [500, 3000])
def test_onnx_matches_torch(exported, n):
    net, path = exported
    s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    p = make_fixture_pair(np.random.default_rng(n), n=n)
    f, c = s.run(OUTPUT_NAMES, {"correspondences": p.corr[None], "tau_m": np.array([p.tau], np.float32)})
    with torch.no_grad():
        tf, tc, _ = net(torch.from_numpy(p.corr)[None], torch.tensor([p.tau]))
    assert f.shape == (1, n, 256) and c.shape == (1, n)
    assert np.abs(c - tc.numpy()).max() < 1e-4
    assert np.abs(f - tf.numpy()).max() < 1e-4


def test_golden_writer(exported, tmp_path):
    net, path = exported
    p = make_fixture_pair(np.random.default_rng(7), n=500)
    write_golden(net, tmp_path / "g.npz", p.corr, p.tau, onnx_path=path, gt=p.gt)
    g = np.load(tmp_path / "g.npz")
    assert g["confidence"].shape == (500,) and g["features"].shape == (500, 256)
    assert g["seeds"].shape == (200,) and g["transforms"].shape == (200, 4, 4)
    assert g["local"].shape == (200, 41) and g["knn_index"].shape == (500, 16)
    t = g["transforms"][int(g["best"])]
    assert np.allclose(t, g["target_from_source"])
