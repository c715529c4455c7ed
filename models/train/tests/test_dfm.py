import math

import numpy as np
import torch

from dfc_train.data import make_fixture_pair, random_rotation
from dfc_train.dfm import (DfmParams, dfm, principal_vector_eigh, principal_vector_power,
                           weighted_procrustes)


def _rot_err_deg(r, rg):
    c = (np.trace(r.T @ rg) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def test_weighted_svd_recovers_clean_motion_and_has_finite_gradients():
    rng = np.random.default_rng(0)
    for trial in range(20):
        r = random_rotation(rng)
        t = rng.uniform(-5, 5, 3)
        x = rng.uniform(-2, 2, (50, 3))
        y = x @ r.T + t
        w = torch.tensor(rng.uniform(0.1, 1.0, 50), requires_grad=True)
        xt = torch.tensor(x, requires_grad=True)
        rr, tt = weighted_procrustes(xt[None], torch.tensor(y)[None], w[None])
        assert np.abs(rr[0].detach().numpy() - r).max() < 1e-6, trial
        assert np.abs(tt[0].detach().numpy() - t).max() < 1e-6, trial
        assert abs(np.linalg.det(rr[0].detach().numpy()) - 1) < 1e-9
        (rr.sum() + tt.sum()).backward()
        assert torch.isfinite(w.grad).all() and torch.isfinite(xt.grad).all()


def test_weighted_svd_fixes_reflection():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (30, 3))
    y = x * np.array([-1.0, 1.0, 1.0])  # a mirror: the best rotation, not the reflection
    rr, _ = weighted_procrustes(torch.tensor(x)[None], torch.tensor(y)[None], torch.ones(1, 30))
    assert abs(np.linalg.det(rr[0].numpy()) - 1) < 1e-9


def test_power_iteration_matches_eigh():
    rng = np.random.default_rng(2)
    a = rng.uniform(0, 1, (5, 41, 41))
    m = torch.tensor((a + a.transpose(0, 2, 1)) / 2, dtype=torch.float32)
    vp = principal_vector_power(m, 100, 1e-9)
    ve = principal_vector_eigh(m)
    assert (vp - ve).abs().max() < 1e-4


def _oracle(n, inlier_ratio, seed, weights):
    p = make_fixture_pair(np.random.default_rng(seed), n=n, inlier_ratio=inlier_ratio, noise_m=0.01)
    x, y = p.corr[:, :3].astype(np.float64), p.corr[:, 3:].astype(np.float64)
    inl = np.linalg.norm(x @ p.gt[:3, :3].T + p.gt[:3, 3] - y, axis=1) < p.tau
    feats = torch.zeros(n, 256)
    feats[torch.from_numpy(inl), 0] = 1.0  # one-hot of inlier vs outlier
    feats[torch.from_numpy(~inl), 1] = 1.0
    # Confidence deliberately uninformative (random): seeds land on both classes.
    conf = torch.from_numpy(np.random.default_rng(seed + 1).uniform(0, 1, n).astype(np.float32))
    out = dfm(torch.from_numpy(p.corr), feats, conf, p.tau, DfmParams(weights=weights))
    return out, p, inl


def test_dfm_with_oracle_features_finds_the_pose():
    for weights in ("power", "eigh"):
        for seed, ratio in [(0, 0.3), (1, 0.1), (2, 0.05)]:
            out, p, inl = _oracle(1000, ratio, seed, weights)
            t = out["target_from_source"].numpy()
            assert _rot_err_deg(t[:3, :3], p.gt[:3, :3]) < 1.0, (weights, seed)
            assert np.linalg.norm(t[:3, 3] - p.gt[:3, 3]) < 0.03, (weights, seed)
            assert int(out["counts"][out["best"]]) >= int(inl.sum()) * 0.95


def test_dfm_shapes_and_seed_order():
    out, _, _ = _oracle(300, 0.3, 5, "power")
    assert out["seeds"].shape == (200,) and out["local"].shape == (200, 41)
    assert out["R"].shape == (200, 3, 3) and out["t"].shape == (200, 3)
    assert (out["local"][:, 0] == out["seeds"]).all()
    # local sets: seed first, then the others ascending, no repeats
    rest = out["local"][:, 1:]
    assert (rest[:, 1:] > rest[:, :-1]).all()
