import numpy as np
import pytest
import torch

from dfc_train.data import make_fixture_pair
from dfc_train.network import DfcNet, NetConfig, graph_max_pool, knn_graph, normalise_pair


def _pair(n, seed=0):
    p = make_fixture_pair(np.random.default_rng(seed), n=n)
    return torch.from_numpy(p.corr)[None], torch.tensor([p.tau])


@pytest.mark.parametrize("n", [17, 200, 1001])
def test_shapes_dynamic_n(n):
    torch.manual_seed(0)
    net = DfcNet().eval()
    c, tau = _pair(n)
    with torch.no_grad():
        f, conf, logits = net(c, tau)
    assert f.shape == (1, n, 256) and conf.shape == (1, n) and logits.shape == (1, n)
    assert torch.allclose(f.norm(dim=-1), torch.ones(1, n), atol=1e-5)
    assert ((conf > 0) & (conf < 1)).all()


def test_knn_matches_brute_force_and_self_first():
    c, tau = _pair(300)
    m = normalise_pair(c, tau)
    idx = knn_graph(m, 16)[0].numpy()
    mm = m[0].double().numpy()
    d = ((mm[:, None] - mm[None]) ** 2).sum(-1)
    ref = np.argsort(d, axis=1, kind="stable")[:, :16]
    assert (idx[:, 0] == np.arange(300)).all()
    assert (np.sort(idx, 1) == np.sort(ref, 1)).mean() > 0.999


def test_normalisation_invariant_to_rigid_motion_of_one_side():
    # Translating either side leaves the normalised coordinates unchanged.
    c, tau = _pair(100)
    c2 = c.clone()
    c2[..., :3] += torch.tensor([5.0, -3.0, 1.0])
    c2[..., 3:] += torch.tensor([-2.0, 7.0, 0.5])
    assert torch.allclose(normalise_pair(c, tau), normalise_pair(c2, tau), atol=1e-4)


def test_neighbour_and_graph_strides_are_permutation_equivariant_point_stride_is_not():
    # The measurement behind the stride-axis choice (ARCHITECTURE-NOTES.md).
    c, tau = _pair(400, seed=3)
    perm = torch.from_numpy(np.random.default_rng(1).permutation(400))
    errs = {}
    for axis in ("neighbour", "graph", "point"):
        torch.manual_seed(0)
        net = DfcNet(NetConfig(stride_axis=axis)).eval()
        with torch.no_grad():
            _, _, a = net(c, tau)
            _, _, b = net(c[:, perm], tau)
        # the largest change of a logit, relative to the spread of the logits
        errs[axis] = float((a[0, perm] - b[0]).abs().max() / a.std())
    assert errs["neighbour"] < 1e-4, errs
    assert errs["graph"] < 1e-4, errs
    assert errs["point"] > 0.1, errs


def test_graph_max_pool_is_the_max_over_neighbours():
    x = torch.randn(1, 5, 7)
    idx = torch.tensor([[[i, (i + 1) % 7, (i + 3) % 7] for i in range(7)]])
    got = graph_max_pool(x, idx)
    for i in range(7):
        want = x[0, :, idx[0, i]].amax(dim=1)
        assert torch.equal(got[0, :, i], want)


@pytest.mark.parametrize("edge", ["paper", "length", "pointnet"])
@pytest.mark.parametrize("degree_input", [False, True])
def test_embeddings_shapes_and_rotation_invariance_of_the_extra_channels(edge, degree_input):
    torch.manual_seed(0)
    net = DfcNet(NetConfig(edge=edge, degree_input=degree_input)).eval()
    c, tau = _pair(300, seed=4)
    with torch.no_grad():
        f, conf, _ = net(c, tau)
    assert f.shape == (1, 300, 256) and conf.shape == (1, 300)
    assert net.edge[0].in_channels == {"paper": 12, "length": 13, "pointnet": 6}[edge] + (
        (1 if edge == "pointnet" else 2) if degree_input else 0)


def test_length_and_degree_channels_ignore_rotations():
    from dfc_train.data import random_rotation
    from dfc_train.network import compatibility_degree, edge_features
    c, tau = _pair(300, seed=5)
    r = torch.from_numpy(random_rotation(np.random.default_rng(2))).float()
    c2 = c.clone()
    c2[..., 3:] = c[..., 3:] @ r.T
    d1, d2 = compatibility_degree(c, tau), compatibility_degree(c2, tau)
    assert torch.allclose(d1, d2, rtol=1e-3, atol=1e-3)
    m1, m2 = normalise_pair(c, tau), normalise_pair(c2, tau)
    idx = knn_graph(m1, 16)
    e1, e2 = edge_features(m1, idx, True), edge_features(m2, idx, True)
    assert torch.allclose(e1[:, 12], e2[:, 12], atol=1e-3)
    # the degree is the learning-free solver's: an inlier of a 30 % pair scores higher
    from dfc_train.data import labels
    p = make_fixture_pair(np.random.default_rng(0), n=300)
    lab = labels(p.corr, p.gt, p.tau).astype(bool)
    d = compatibility_degree(torch.from_numpy(p.corr)[None], torch.tensor([p.tau]))[0].numpy()
    assert d[lab].mean() > 3 * d[~lab].mean()
