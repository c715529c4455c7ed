#!/usr/bin/env python3
"""Recompute ``tests/data/fpfh_golden/fpfh_open3d.txt`` from ``input.txt`` with plain numpy.

An independent, readable reference of Open3D 0.20's legacy FPFH (``compute_fpfh_feature``), to show
that the golden file is reproducible from its input alone and to document the exact formula a
reimplementation (dfc's) must follow:

- neighbours of point i: the up to ``max_nn`` nearest points with squared distance <= r^2, nearest
  first; the first one (i itself, distance 0) is skipped;
- SPFH(i): for each other neighbour j, the pair features (phi, alpha, theta) of (p_i, n_i, p_j, n_j)
  with Open3D's source/target swap, binned into 11 bins each (phi over [-pi, pi], alpha and theta
  over [-1, 1], clamped), each count worth 100 / (number of neighbours - 1);
- FPFH(i): per 11-bin block, 100 * (sum_j SPFH(j) / d_ij^2) / (block sum of that), skipping d = 0,
  plus SPFH(i).

Numpy only, brute-force neighbour search (fine for a few thousand points).

Usage::

    python3 scripts/check_fpfh_golden.py [--dir tests/data/fpfh_golden] [--radius 0.25] [--max-nn 100]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def neighbours(points: np.ndarray, radius: float, max_nn: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Hybrid search for every point: (indices, squared distances), nearest first."""
    out = []
    for p in points:
        d2 = np.sum((points - p) ** 2, axis=1)
        idx = np.nonzero(d2 <= radius * radius)[0]
        idx = idx[np.argsort(d2[idx], kind="stable")][:max_nn]
        out.append((idx, d2[idx]))
    return out


def pair_features(p1, n1, p2, n2) -> tuple[float, float, float] | None:
    """Open3D's ComputePairFeatures: (phi, alpha, theta), or None where it returns zeros."""
    dp = p2 - p1
    d = np.linalg.norm(dp)
    if d == 0.0:
        return None
    a1 = np.dot(n1, dp) / d
    a2 = np.dot(n2, dp) / d
    if np.arccos(abs(a1)) > np.arccos(abs(a2)):
        n1, n2, dp = n2, n1, -dp
        theta = -a2
    else:
        theta = a1
    v = np.cross(dp, n1)
    vn = np.linalg.norm(v)
    if vn == 0.0:
        return None
    v = v / vn
    w = np.cross(n1, v)
    alpha = np.dot(v, n2)
    phi = np.arctan2(np.dot(w, n2), np.dot(n1, n2))
    return phi, alpha, theta


def fpfh(points: np.ndarray, normals: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """(N, 33) FPFH as Open3D 0.20 computes it."""
    nbrs = neighbours(points, radius, max_nn)
    n = len(points)
    spfh = np.zeros((n, 33))
    for i, (idx, _) in enumerate(nbrs):
        if len(idx) <= 1:
            continue
        incr = 100.0 / (len(idx) - 1)
        for j in idx[1:]:
            pf = pair_features(points[i], normals[i], points[j], normals[j])
            # Open3D bins a zero feature vector like any other (phi=0, alpha=0, theta=0).
            phi, alpha, theta = pf if pf is not None else (0.0, 0.0, 0.0)
            bins = (
                int(np.floor(11 * (phi + np.pi) / (2.0 * np.pi))),
                int(np.floor(11 * (alpha + 1.0) * 0.5)),
                int(np.floor(11 * (theta + 1.0) * 0.5)),
            )
            for b, h in enumerate(bins):
                spfh[i, 11 * b + min(max(h, 0), 10)] += incr
    feat = np.zeros((n, 33))
    for i, (idx, d2) in enumerate(nbrs):
        if len(idx) <= 1:
            continue
        acc = np.zeros(33)
        for j, dd in zip(idx[1:], d2[1:]):
            if dd == 0.0:
                continue
            acc += spfh[j] / dd
        sums = acc.reshape(3, 11).sum(axis=1)
        scale = np.where(sums != 0.0, 100.0 / np.where(sums != 0.0, sums, 1.0), 0.0)
        feat[i] = acc * np.repeat(scale, 11) + spfh[i]
    return feat


def main() -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dir", default=os.path.join(here, "..", "tests", "data", "fpfh_golden"))
    parser.add_argument("--radius", type=float, default=0.25)
    parser.add_argument("--max-nn", type=int, default=100)
    parser.add_argument("--tol", type=float, default=1e-4, help="max abs difference allowed (bins are 0..200)")
    args = parser.parse_args()

    data = np.loadtxt(os.path.join(args.dir, "input.txt"), dtype=np.float64, ndmin=2)
    golden = np.loadtxt(os.path.join(args.dir, "fpfh_open3d.txt"), dtype=np.float64, ndmin=2)
    ours = fpfh(data[:, :3], data[:, 3:6], args.radius, args.max_nn)
    diff = np.abs(ours - golden)
    bad = int(np.sum(np.any(diff > args.tol, axis=1)))
    print(f"{len(data)} points: max |diff| = {diff.max():.3g}, rows over {args.tol}: {bad}")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
