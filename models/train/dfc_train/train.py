"""Training loop: `python -m dfc_train.train --data DIR --out RUN [--epochs E] [--resume]`.

One pair per forward pass (pairs differ in N); `--batch B` accumulates the gradients of B pairs
per optimiser step. Each epoch visits every pair once in a seeded order, each with a fresh seeded
augmentation. After every epoch `RUN/last.pt` is written (model, optimiser, epoch, RNG states,
config) and `RUN/epoch_XXXX.pt` kept; `--resume` continues from `RUN/last.pt`. Every step is
logged to `RUN/train.log` (tab-separated) and to stdout.
"""

from __future__ import annotations

import argparse
import json
import random
import time
from pathlib import Path

import numpy as np
import torch

from .data import Pair, augment, labels, list_pairs, load_pair
from .dfm import DfmParams, dfm
from .loss import LAMBDA, dfc_loss
from .network import DfcNet, NetConfig


def set_seeds(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def train_step(net: DfcNet, pair, dfm_params: DfmParams, lam: float = LAMBDA):
    """Forward + loss on one (already augmented) pair; returns (loss tensor, parts dict)."""
    corr = torch.from_numpy(pair.corr)
    lab = torch.from_numpy(labels(pair.corr, pair.gt, pair.tau))
    feats, _conf, logits = net(corr[None], torch.tensor([pair.tau], dtype=torch.float32))
    out = dfm(corr, feats[0], torch.sigmoid(logits[0]), pair.tau, dfm_params)
    b = out["best"]
    total, parts = dfc_loss(logits[0], lab, out["R"][b], out["t"][b], torch.from_numpy(pair.gt), lam)
    parts["inliers"] = int(out["counts"][b])
    parts["true_inliers"] = int(lab.sum())
    return total, parts


def save_checkpoint(path: Path, net, opt, epoch: int, args: dict, rng: np.random.Generator, step: int = 0) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save({
        "model": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch, "step": step,
        "net_config": net.cfg.to_dict(), "args": args, "numpy_rng": rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(),
    }, tmp)
    tmp.replace(path)


def load_model(path: str | Path) -> DfcNet:
    """A network in eval mode from a checkpoint written by this module."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    net = DfcNet(NetConfig(**ck["net_config"]))
    net.load_state_dict(ck["model"])
    return net.eval()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="folder of .npz pairs (see README.md)")
    ap.add_argument("--out", required=True, help="run folder: checkpoints and train.log")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=1, help="pairs per optimiser step")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--k", type=int, default=16, help="neighbours of the 6-D kNN graph")
    ap.add_argument("--stride-axis", default="neighbour", choices=["neighbour", "graph", "point"])
    ap.add_argument("--edge", default="paper", choices=["paper", "length", "pointnet"],
                    help="edge embedding (see network.NetConfig.edge)")
    ap.add_argument("--degree-input", action="store_true", help="the compatibility-degree channels (NetConfig.degree_input)")
    ap.add_argument("--init", default="", help="start from this checkpoint's weights (a new run); input channels "
                    "the checkpoint lacks start at zero, per-edge 1x1 convolutions become per-point ones")
    ap.add_argument("--weights", default="power", choices=["power", "eigh"])
    ap.add_argument("--no-augment", action="store_true")
    ap.add_argument("--max-corr", type=int, default=0,
                    help="subsample each pair to at most this many correspondences per step (seeded; 0: all)")
    ap.add_argument("--max-seconds", type=float, default=0.0, help="stop after this long (0: no limit), checkpointing first")
    ap.add_argument("--lam", type=float, default=LAMBDA,
                    help="weight of the pose loss (default 0.01, the paper's; t is in metres)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    a = ap.parse_args(argv)

    torch.set_num_threads(a.threads)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    files = list_pairs(a.data)
    pairs = [load_pair(f) for f in files]
    set_seeds(a.seed)
    net = DfcNet(NetConfig(k=a.k, stride_axis=a.stride_axis, edge=a.edge, degree_input=a.degree_input))
    if a.init:
        ck = torch.load(a.init, map_location="cpu", weights_only=False)
        own = net.state_dict()
        for name, w in ck["model"].items():
            if name in own and w.ndim == 4 and own[name].ndim == 3 and w.shape[3] == 1:
                w = w[..., 0]  # a per-edge 1x1 Conv2d into a per-point 1x1 Conv1d (stride_axis="graph")
            if name in own and own[name].shape != w.shape and own[name].ndim == w.ndim >= 2 \
                    and own[name].shape[0] == w.shape[0] and own[name].shape[1] > w.shape[1]:
                padded = torch.zeros_like(own[name])
                padded[:, : w.shape[1]] = w
                w = padded
            own[name] = w
        net.load_state_dict(own)
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    dfm_params = DfmParams(weights=a.weights)
    rng = np.random.default_rng(a.seed)
    start_epoch, step = 0, 0
    last = out / "last.pt"
    if a.resume:
        if not last.exists():
            raise SystemExit(f"--resume: no checkpoint at {last}")
        ck = torch.load(last, map_location="cpu", weights_only=False)
        net = DfcNet(NetConfig(**ck["net_config"]))
        net.load_state_dict(ck["model"])
        opt = torch.optim.Adam(net.parameters(), lr=a.lr)
        opt.load_state_dict(ck["optimizer"])
        rng.bit_generator.state = ck["numpy_rng"]
        torch.set_rng_state(ck["torch_rng"])
        start_epoch = ck["epoch"] + 1
        step = ck.get("step", 0)
    log = open(out / "train.log", "a", encoding="utf-8")
    if start_epoch == 0:
        log.write("# " + json.dumps(vars(a)) + f"\t{len(pairs)} pairs\n")
        log.write("epoch\tstep\tpair\tloss\tbce\tpose\tinliers\ttrue_inliers\tseconds\n")
    t0 = time.time()
    net.train()
    for epoch in range(start_epoch, a.epochs):
        order = rng.permutation(len(pairs))
        opt.zero_grad()
        for j, i in enumerate(order):
            p = pairs[i] if a.no_augment else augment(pairs[i], rng)
            if a.max_corr and p.corr.shape[0] > a.max_corr:
                keep = np.sort(rng.choice(p.corr.shape[0], a.max_corr, replace=False))
                p = Pair(p.corr[keep], p.gt, p.tau, p.name)
            loss, parts = train_step(net, p, dfm_params, a.lam)
            (loss / a.batch).backward()
            if (j + 1) % a.batch == 0 or j + 1 == len(order):
                opt.step()
                opt.zero_grad()
            step += 1
            line = (f"{epoch}\t{step}\t{pairs[i].name}\t{parts['loss']:.5f}\t{parts['bce']:.5f}\t"
                    f"{parts['pose']:.5f}\t{parts['inliers']}\t{parts['true_inliers']}\t{time.time() - t0:.1f}")
            log.write(line + "\n")
            log.flush()
            print(line, flush=True)
        save_checkpoint(last, net, opt, epoch, vars(a), rng, step)
        save_checkpoint(out / f"epoch_{epoch:04d}.pt", net, opt, epoch, vars(a), rng, step)
        if a.max_seconds and time.time() - t0 > a.max_seconds:
            log.write(f"# stopped after epoch {epoch}: --max-seconds {a.max_seconds}\n")
            break
    log.close()


if __name__ == "__main__":
    main()
