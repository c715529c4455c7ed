"""Training pairs (`.npz`, see ../README.md) from a `pairs.tsv` manifest, through the `dfc` wheel.

    python models/train/scripts/make_training_data.py MANIFEST OUT_DIR [--preset indoor|outdoor]

For every pair of the manifest (normally made by `dfc synth`): both clouds are read, downsampled at
the pair's protocol voxel (`voxel_m` column), and matched by dfc-core's own normals + FPFH +
nearest-neighbour matching (the same code and configuration as `dfc register --preset P`), so the
network trains on exactly what it sees at inference. Written per pair, `OUT_DIR/NAME.npz`:

- `corr` float32 [N, 6], `gt` float64 [4, 4] (target_from_source), `tau` (metres: the preset's);
- `geometric` float64 [4, 4]: the learning-free solver's transform, `geometric_ok` (bool): whether it
  was within the manifest's RE/TE thresholds (for diagnostics only; training ignores them).

Needs only numpy and the `dfc` wheel (`maturin develop` in crates/dfc-py, or `pip install` it).
Never run it on ../shared/data: that is the validation set.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

import dfc


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("manifest")
    ap.add_argument("out")
    ap.add_argument("--preset", default="indoor", choices=["indoor", "outdoor", "object"])
    a = ap.parse_args(argv)

    manifest = Path(a.manifest)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(manifest, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    t0 = time.time()
    ok = 0
    for i, row in enumerate(rows):
        src = dfc.read_cloud(manifest.parent / row["source"])
        tgt = dfc.read_cloud(manifest.parent / row["target"])
        gt = np.array([float(v) for v in row["target_from_source"].split()], dtype=np.float64).reshape(4, 4)
        cfg = dfc.Config(preset=a.preset, voxel_size_m=float(row["voxel_m"]), refine=False)
        reg = dfc.Registrar(cfg).register(src, tgt)
        s, t = reg.correspondences
        corr = np.concatenate([s, t], axis=1).astype(np.float32)
        est = reg.target_from_source
        good = (rotation_error_deg(est, gt) < float(row["re_max_deg"])
                and float(np.linalg.norm(est[:3, 3] - gt[:3, 3])) < float(row["te_max_m"]))
        ok += good
        np.savez(out / f"{row['name']}.npz", corr=corr, gt=gt, tau=np.float64(reg.inlier_threshold_m),
                 geometric=est, geometric_ok=np.bool_(good), dataset=row["dataset"])
        print(f"{i + 1}/{len(rows)}\t{row['name']}\t{corr.shape[0]} corr\tgeometric {'ok' if good else 'fail'}"
              f"\t{time.time() - t0:.0f} s", flush=True)
    print(f"{len(rows)} pairs written to {out}; geometric registered {ok}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
