"""Checkpoint -> ONNX, and the parity golden file.

    python -m dfc_train.export --checkpoint RUN/last.pt --onnx OUT.onnx [--golden OUT.npz]

The ONNX model (opset 18, one file, weights inside, N symbolic):

    inputs:  correspondences  float32 [1, N, 6]   source xyz, target xyz, metres, raw
             tau_m            float32 [1]         the inlier threshold, metres
             knn_index        int64   [1, N, k]   with --knn-input: the 6-D graph, built by the caller
             degree           float32 [1, N]      degree_input networks: the compatibility degree
    outputs: features         float32 [1, N, 256] L2-normalised rows
             confidence       float32 [1, N]      sigmoid of the weighting head

Normalisation is inside the graph (Rust passes raw correspondences); so is the 6-D kNN graph
unless --knn-input. N must be at least the graph's k. `--knn-input` exports of
`stride_axis="graph"` networks (the shipped ones) go through `inference.InferenceNet`.

The golden file (`.npz`) holds fixed correspondences and what this PyTorch reference makes of
them: `confidence`, `features`, `knn_index` (the 6-D graph), `seeds`, per seed its local set,
weights, R, t, inlier count and score, the winner `best` and `target_from_source`; plus the
margins that tell how safe the discrete choices are (see README.md).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .data import make_fixture_pair
from .dfm import DfmParams, dfm
from .inference import InferenceNet
from .network import DfcNet, compatibility_degree, knn_graph, normalise_pair
from .strip import strip_metadata
from .train import load_model

INPUT_NAMES = ["correspondences", "tau_m"]
OUTPUT_NAMES = ["features", "confidence"]
OPSET = 18


class Exported(nn.Module):
    """The inference graph: (correspondences, tau_m) -> (features, confidence)."""

    def __init__(self, net: DfcNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor):
        feats, conf, _ = self.net(correspondences, tau_m)
        return feats, conf


class ExportedKnnInput(Exported):
    """The variant without the kNN inside: (correspondences, tau_m, knn_index) -> same."""

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor, knn_index: torch.Tensor):
        feats, conf, _ = self.net(correspondences, tau_m, knn_index)
        return feats, conf


class ExportedDegree(Exported):
    """`degree_input` models: (correspondences, tau_m, degree) -> same."""

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor, degree: torch.Tensor):
        feats, conf, _ = self.net(correspondences, tau_m, None, degree)
        return feats, conf


class ExportedRows(nn.Module):
    """`stride_axis="graph"` networks with the graph from outside: `InferenceNet` (row layout,
    BatchNorm folded, EdgeConv split by linearity), the same inputs as the classes above."""

    def __init__(self, net: DfcNet) -> None:
        super().__init__()
        self.net = InferenceNet(net)

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor, knn_index: torch.Tensor,
                degree: torch.Tensor | None = None):
        return self.net(correspondences, tau_m, knn_index, degree)


class ExportedKnnDegree(Exported):
    """`degree_input` models with the graph from outside: (correspondences, tau_m, knn_index, degree)."""

    def forward(self, correspondences: torch.Tensor, tau_m: torch.Tensor, knn_index: torch.Tensor,
                degree: torch.Tensor):
        feats, conf, _ = self.net(correspondences, tau_m, knn_index, degree)
        return feats, conf


def export_onnx(net: DfcNet, path: str | Path, n_example: int = 500, knn_input: bool = False) -> Path:
    """Writes `path` (single file, dynamic N) and returns it. With knn_input, the graph takes
    `knn_index` int64 [1, N, k] (row i: the k nearest correspondences of i in the normalised
    6-D space, i itself first) instead of building it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    net = net.eval()
    p = make_fixture_pair(np.random.default_rng(123), n=n_example)
    args = (torch.from_numpy(p.corr)[None], torch.tensor([p.tau], dtype=torch.float32))
    n_dim = torch.export.Dim("N", min=net.cfg.k, max=100_000)
    shapes = {"correspondences": {1: n_dim}, "tau_m": None}
    module, names = Exported(net).eval(), list(INPUT_NAMES)
    if knn_input:
        args = args + (knn_graph(normalise_pair(args[0], args[1]), net.cfg.k),)
        shapes["knn_index"] = {1: n_dim}
        module, names = ExportedKnnInput(net).eval(), names + ["knn_index"]
    if net.cfg.degree_input:
        # The N x N degree is computed by the caller (dfc-core, 3 ms at N = 5000), never in ONNX.
        args = args + (compatibility_degree(args[0], args[1]),)
        shapes["degree"] = {1: n_dim}
        module = (ExportedKnnDegree if knn_input else ExportedDegree)(net).eval()
        names = names + ["degree"]
    if knn_input and net.cfg.stride_axis == "graph" and net.cfg.edge != "pointnet":
        module = ExportedRows(net).eval()
    with torch.no_grad():
        prog = torch.onnx.export(
            module, args, dynamo=True, opset_version=OPSET,
            input_names=names, output_names=OUTPUT_NAMES,
            dynamic_shapes=shapes, external_data=False, verbose=False,
        )
    prog.save(str(path), external_data=False)
    # The exporter's per-node stack traces name this machine's paths: not shipped (strip.py).
    strip_metadata(path)
    return path


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _margin_sorted(values: np.ndarray, cut: int) -> float:
    """Gap between the cut-th and (cut+1)-th of values sorted descending (inf if none)."""
    v = np.sort(values)[::-1]
    return float(v[cut - 1] - v[cut]) if cut < v.shape[0] else float("inf")


def write_golden(net: DfcNet, path: str | Path, corr: np.ndarray, tau: float,
                 params: DfmParams | None = None, onnx_path: str | Path | None = None,
                 gt: np.ndarray | None = None) -> dict:
    """Runs the reference on corr [N, 6] (f32, metres) and writes the golden `.npz`."""
    params = params or DfmParams()
    net = net.eval()
    c = torch.from_numpy(np.ascontiguousarray(corr, dtype=np.float32))
    tau_t = torch.tensor([tau], dtype=torch.float32)
    with torch.no_grad():
        feats, conf, _ = net(c[None], tau_t)
        knn = knn_graph(normalise_pair(c[None], tau_t), net.cfg.k)[0]
        out = dfm(c, feats[0], conf[0], tau, params)
    f = feats[0].numpy()
    cf = conf[0].numpy()
    seeds = out["seeds"].numpy()
    # Margins of the discrete choices: the confidence gap at the seed cut, and per seed the gap
    # between its k-th and (k+1)-th nearest feature distances.
    d2 = 2.0 - 2.0 * (f[seeds] @ f.T)
    d2[np.arange(seeds.shape[0]), seeds] = np.inf
    d2s = np.sort(d2, axis=1)
    k = params.k
    knn_gap = d2s[:, k] - d2s[:, k - 1]
    m6 = normalise_pair(c[None], tau_t)[0].numpy().astype(np.float64)
    dd = ((m6[:, None, :] - m6[None, :, :]) ** 2).sum(-1)
    dds = np.sort(dd, axis=1)
    kg = net.cfg.k
    # the graph's order matters at two cuts: k (membership) and k/2 (the strided scale)
    graph_gap = float(min((dds[:, kg] - dds[:, kg - 1]).min(), (dds[:, kg // 2] - dds[:, kg // 2 - 1]).min()))
    tf = np.zeros((seeds.shape[0], 4, 4))
    tf[:, :3, :3] = out["R"].numpy()
    tf[:, :3, 3] = out["t"].numpy()
    tf[:, 3, 3] = 1.0
    meta = {
        "num_seeds": params.num_seeds, "k": params.k, "sigma": params.sigma, "weights": params.weights,
        "power_iterations": params.power_iterations, "power_tol": params.power_tol,
        "graph_k": net.cfg.k, "stride_axis": net.cfg.stride_axis,
        "tolerances": {"confidence": 1e-4, "features": 1e-4, "transform": 1e-5},
    }
    if onnx_path is not None:
        meta["onnx"] = Path(onnx_path).name
        meta["onnx_sha256"] = sha256(onnx_path)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, corr=c.numpy(), tau=np.float64(tau), confidence=cf, features=f,
        knn_index=knn.numpy().astype(np.int64), seeds=seeds.astype(np.int64),
        local=out["local"].numpy().astype(np.int64), weights=out["weights"].numpy(),
        transforms=tf, counts=out["counts"].numpy().astype(np.int64), scores=out["scores"].numpy(),
        best=np.int64(out["best"]), target_from_source=out["target_from_source"].numpy(),
        seed_conf_gap=np.float64(_margin_sorted(cf, params.num_seeds)),
        knn_gap=knn_gap.astype(np.float64), graph_gap=np.float64(graph_gap),
        gt=np.eye(4) if gt is None else np.asarray(gt, dtype=np.float64),
        meta=np.array(json.dumps(meta)),
    )
    return meta


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Export a checkpoint to ONNX and write the parity golden file.")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--onnx", required=True)
    ap.add_argument("--knn-input", action="store_true", help="export the variant that takes knn_index")
    ap.add_argument("--golden", help="also write the golden .npz here (fixed fixture correspondences)")
    ap.add_argument("--golden-n", type=int, default=500)
    ap.add_argument("--golden-seed", type=int, default=2024)
    a = ap.parse_args(argv)
    net = load_model(a.checkpoint)
    path = export_onnx(net, a.onnx, knn_input=a.knn_input)
    print(f"wrote {path} sha256 {sha256(path)}")
    if a.golden:
        p = make_fixture_pair(np.random.default_rng(a.golden_seed), n=a.golden_n, inlier_ratio=0.3)
        meta = write_golden(net, a.golden, p.corr, p.tau, onnx_path=path, gt=p.gt)
        print(f"wrote {a.golden}: {json.dumps(meta)}")


if __name__ == "__main__":
    main()
