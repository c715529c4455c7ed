"""Training pairs on disk, augmentation, labels, and synthetic *test fixtures*.

On-disk format (written by the Rust side: `dfc synth` pairs, correspondences by dfc-core's own
FPFH + matching at the protocol voxel), one `.npz` per pair:

- `corr`  float32 [N, 6]: source xyz, target xyz of each correspondence, metres;
- `gt`    float64 [4, 4]: target_from_source (p_target = gt * p_source);
- `tau`   float scalar:   the inlier threshold in metres (0.10 indoor, 0.60 outdoor).

Extra keys are ignored. `make_fixture_pair` makes small synthetic pairs for the tests and smoke
runs only (random points, a random rigid motion, noisy inliers, uniform outliers): files it
writes are named `fixture_*.npz` and carry `fixture = True`. They are never training data for a
shipped model.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class Pair:
    corr: np.ndarray  # float32 [N, 6]
    gt: np.ndarray  # float64 [4, 4]
    tau: float
    name: str = ""


def load_pair(path: str | Path) -> Pair:
    """Reads one pair, checking shapes and dtypes with a clear error."""
    path = Path(path)
    with np.load(path) as z:
        for key in ("corr", "gt", "tau"):
            if key not in z:
                raise ValueError(f"missing array '{key}' in {path}")
        corr = np.asarray(z["corr"], dtype=np.float32)
        gt = np.asarray(z["gt"], dtype=np.float64)
        tau = float(z["tau"])
    if corr.ndim != 2 or corr.shape[1] != 6 or corr.shape[0] < 3:
        raise ValueError(f"corr must be [N >= 3, 6], got {list(corr.shape)} in {path}")
    if gt.shape != (4, 4):
        raise ValueError(f"gt must be [4, 4], got {list(gt.shape)} in {path}")
    if not (tau > 0 and math.isfinite(tau)):
        raise ValueError(f"tau must be a positive number of metres, got {tau} in {path}")
    if not np.isfinite(corr).all():
        raise ValueError(f"corr has non-finite values in {path}")
    return Pair(corr, gt, tau, path.stem)


def list_pairs(directory: str | Path) -> list[Path]:
    files = sorted(Path(directory).glob("*.npz"))
    if not files:
        raise ValueError(f"no .npz pairs in {directory}")
    return files


def labels(corr: np.ndarray, gt: np.ndarray, tau: float) -> np.ndarray:
    """l_i = [||R_g x_i + t_g - y_i|| < tau], float32 [N]."""
    x = corr[:, :3].astype(np.float64)
    y = corr[:, 3:].astype(np.float64)
    r = np.linalg.norm(x @ gt[:3, :3].T + gt[:3, 3] - y, axis=1)
    return (r < tau).astype(np.float32)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation by an angle uniform in [0, 360) degrees about a uniformly random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, 2.0 * math.pi)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def augment(pair: Pair, rng: np.random.Generator, noise_frac_tau: float = 0.05) -> Pair:
    """The paper's augmentation: independent random rotations (any angle, random axis) of the
    source and the target about their centroids, and Gaussian noise of std noise_frac_tau * tau
    on every coordinate. gt is updated so that it stays target_from_source."""
    x = pair.corr[:, :3].astype(np.float64)
    y = pair.corr[:, 3:].astype(np.float64)
    ra, rb = random_rotation(rng), random_rotation(rng)
    cx, cy = x.mean(axis=0), y.mean(axis=0)
    a = np.eye(4)
    a[:3, :3], a[:3, 3] = ra, cx - ra @ cx  # x' = A x
    b = np.eye(4)
    b[:3, :3], b[:3, 3] = rb, cy - rb @ cy  # y' = B y
    x2 = x @ ra.T + a[:3, 3]
    y2 = y @ rb.T + b[:3, 3]
    sigma = noise_frac_tau * pair.tau
    x2 += rng.normal(scale=sigma, size=x2.shape)
    y2 += rng.normal(scale=sigma, size=y2.shape)
    gt2 = b @ pair.gt @ np.linalg.inv(a)
    return Pair(np.concatenate([x2, y2], axis=1).astype(np.float32), gt2, pair.tau, pair.name)


def make_fixture_pair(rng: np.random.Generator, n: int = 500, inlier_ratio: float = 0.3,
                      tau: float = 0.1, extent_m: float = 3.0, noise_m: float = 0.01) -> Pair:
    """TEST FIXTURE ONLY: a random rigid motion, n correspondences, inliers y = T x + noise,
    outliers with y uniform in the box that the inliers' targets span."""
    x = rng.uniform(0.0, extent_m, size=(n, 3))
    r = random_rotation(rng)
    t = rng.uniform(-extent_m, extent_m, size=3)
    y = x @ r.T + t
    n_in = int(round(n * inlier_ratio))
    y[:n_in] += rng.normal(scale=noise_m, size=(n_in, 3))
    lo, hi = y.min(axis=0), y.max(axis=0)
    y[n_in:] = rng.uniform(lo, hi, size=(n - n_in, 3))
    perm = rng.permutation(n)
    gt = np.eye(4)
    gt[:3, :3], gt[:3, 3] = r, t
    corr = np.concatenate([x[perm], y[perm]], axis=1).astype(np.float32)
    return Pair(corr, gt, tau, "fixture")


def write_fixtures(directory: str | Path, count: int, n: int, seed: int) -> list[Path]:
    """Writes `count` fixture pairs `fixture_XXXX.npz` (with `fixture = True`)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        p = make_fixture_pair(rng, n=n, inlier_ratio=float(rng.uniform(0.1, 0.5)))
        path = directory / f"fixture_{i:04d}.npz"
        np.savez(path, corr=p.corr, gt=p.gt, tau=np.float64(p.tau), fixture=True)
        out.append(path)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description="Write synthetic test-fixture pairs (not training data).")
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    for p in write_fixtures(a.out, a.count, a.n, a.seed):
        print(p)


if __name__ == "__main__":
    main()
