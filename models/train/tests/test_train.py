import numpy as np
import torch

from dfc_train import train
from dfc_train.data import augment, labels, load_pair, make_fixture_pair, write_fixtures
from dfc_train.dfm import DfmParams
from dfc_train.network import DfcNet


def test_augmentation_keeps_labels_consistent():
    rng = np.random.default_rng(0)
    p = make_fixture_pair(rng, n=400, noise_m=0.0)
    a = augment(p, rng, noise_frac_tau=0.0)
    assert (labels(p.corr, p.gt, p.tau) == labels(a.corr, a.gt, a.tau)).all()
    r = a.gt[:3, :3]
    assert np.abs(r @ r.T - np.eye(3)).max() < 1e-9


def test_fixture_roundtrip(tmp_path):
    f = write_fixtures(tmp_path, 2, 100, 0)
    p = load_pair(f[0])
    assert p.corr.shape == (100, 6) and p.corr.dtype == np.float32 and p.gt.shape == (4, 4)


def test_loss_decreases_overfitting_tiny_set():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pairs = [make_fixture_pair(rng, n=300, inlier_ratio=0.3) for _ in range(2)]
    net = DfcNet()
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for step in range(40):
        loss, parts = train.train_step(net, pairs[step % 2], DfmParams())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["loss"])
    first, last = np.mean(losses[:6]), np.mean(losses[-6:])
    assert last < 0.7 * first, (first, last)


def test_train_cli_checkpoints_and_resumes(tmp_path):
    data = tmp_path / "data"
    write_fixtures(data, 2, 120, 0)
    out = tmp_path / "run"
    train.main(["--data", str(data), "--out", str(out), "--epochs", "1", "--max-corr", "100"])
    assert (out / "last.pt").exists() and (out / "epoch_0000.pt").exists()
    train.main(["--data", str(data), "--out", str(out), "--epochs", "2", "--resume"])
    ck = torch.load(out / "last.pt", weights_only=False)
    assert ck["epoch"] == 1
    log = (out / "train.log").read_text().splitlines()
    assert sum(1 for l in log if not l.startswith(("#", "epoch"))) == 4
