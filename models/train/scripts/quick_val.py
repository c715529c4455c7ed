"""Quick validation of checkpoints on `.npz` pairs (as make_training_data.py writes them): the
PyTorch network + reference DFM (no refinement, no ICP), success under RE / TE thresholds, beside
the learning-free solver's result stored in the file (`geometric_ok`, no ICP either).

    python scripts/quick_val.py DIR CHECKPOINT... [--re 15 --te 0.3] [--limit N]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dfc_train.data import list_pairs  # noqa: E402
from dfc_train.dfm import DfmParams, dfm  # noqa: E402
from dfc_train.train import load_model  # noqa: E402


def errors(est: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    c = (np.trace(est[:3, :3].T @ gt[:3, :3]) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c)))), float(np.linalg.norm(est[:3, 3] - gt[:3, 3]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--re", type=float, default=15.0)
    ap.add_argument("--te", type=float, default=0.3)
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    files = list_pairs(a.dir)
    if a.limit:
        files = files[: a.limit]
    data = [np.load(f) for f in files]
    geo = sum(bool(z["geometric_ok"]) for z in data)
    print(f"{a.dir}: {len(files)} pairs; learning-free solver (file): {geo}")
    for ck in a.checkpoints:
        net = load_model(ck)
        ok, auc_hits = 0, []
        for z in data:
            corr = torch.from_numpy(np.asarray(z["corr"], dtype=np.float32))
            gt = np.asarray(z["gt"])
            tau = float(z["tau"])
            with torch.no_grad():
                f, c, _ = net(corr[None], torch.tensor([tau], dtype=torch.float32))
                out = dfm(corr, f[0], c[0], tau, DfmParams())
            re, te = errors(out["target_from_source"].numpy(), gt)
            ok += re < a.re and te < a.te
            # precision of the top-200 confidences
            r = np.linalg.norm(z["corr"][:, :3] @ gt[:3, :3].T + gt[:3, 3] - z["corr"][:, 3:], axis=1) < tau
            top = np.argsort(-c[0].numpy())[:200]
            auc_hits.append(r[top].mean() / max(r.mean(), 1e-9))
        print(f"  {ck}: dfc {ok}/{len(files)}; top-200 precision / inlier ratio (median lift) {np.median(auc_hits):.2f}",
              flush=True)


if __name__ == "__main__":
    main()
