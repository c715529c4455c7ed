"""Forward-time measurement behind ARCHITECTURE-NOTES.md: torch and onnxruntime, N = 1000, 5000.

    python scripts/bench_forward.py [--threads 2] [--repeats 5]

Prints the minimum over repeats (ms) for: the kNN graph alone, the torch forward, ORT with the
kNN inside the graph, ORT with knn_index as input (kNN excluded), per graph k.
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dfc_train.data import make_fixture_pair  # noqa: E402
from dfc_train.export import export_onnx  # noqa: E402
from dfc_train.network import DfcNet, NetConfig, compatibility_degree, knn_graph, normalise_pair  # noqa: E402


def best(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts) * 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ks", default="16,20")
    ap.add_argument("--stride-axes", default="neighbour", help="comma-separated NetConfig.stride_axis values")
    ap.add_argument("--shipped", action="store_true",
                    help="the shipped models' embedding (edge='length', degree_input=True)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"load average {os.getloadavg()}, threads {a.threads}, torch {torch.__version__}, ort {ort.__version__}")
    tmp = Path(tempfile.mkdtemp())
    for sa, k in [(sa, int(s)) for sa in a.stride_axes.split(",") for s in a.ks.split(",")]:
        torch.manual_seed(0)
        extra = {"edge": "length", "degree_input": True} if a.shipped else {}
        net = DfcNet(NetConfig(k=k, stride_axis=sa, **extra)).eval()
        p_in = export_onnx(net, tmp / f"in{sa}{k}.onnx")
        p_ex = export_onnx(net, tmp / f"ex{sa}{k}.onnx", knn_input=True)
        so = ort.SessionOptions()
        so.intra_op_num_threads = a.threads
        s_in = ort.InferenceSession(str(p_in), so, providers=["CPUExecutionProvider"])
        s_ex = ort.InferenceSession(str(p_ex), so, providers=["CPUExecutionProvider"])
        for n in (1000, 5000):
            pr = make_fixture_pair(np.random.default_rng(n), n=n)
            c = torch.from_numpy(pr.corr)[None]
            tau = torch.tensor([pr.tau])
            with torch.no_grad():
                idx = knn_graph(normalise_pair(c, tau), k)
                t_knn = best(lambda: knn_graph(normalise_pair(c, tau), k), a.repeats)
                t_torch = best(lambda: net(c, tau), a.repeats)
            feeds = {"correspondences": pr.corr[None], "tau_m": np.array([pr.tau], np.float32)}
            if net.cfg.degree_input:
                feeds["degree"] = compatibility_degree(c, tau).numpy()
            t_in = best(lambda: s_in.run(None, feeds), a.repeats)
            feeds_ex = dict(feeds, knn_index=idx.numpy())
            t_ex = best(lambda: s_ex.run(None, feeds_ex), a.repeats)
            print(f"{sa} k={k} N={n}: torch knn {t_knn:.1f} ms, torch forward {t_torch:.1f} ms, "
                  f"ORT (kNN inside) {t_in:.1f} ms, ORT (knn_index input) {t_ex:.1f} ms", flush=True)


if __name__ == "__main__":
    main()
