#!/usr/bin/env python3
"""Precision and recall of ``verified``, per set and over several sets together, from ``dfc eval --json``.

Of the answers called verified, precision is the fraction that are right (RE and TE under the
manifest's thresholds); of the right answers, recall is the fraction called verified. The issue's
target: precision >= 0.95 and recall >= 0.90 on the real, cropped-real and synthetic low-overlap
sets together.

``--sweep`` also recomputes both for other values of ``verify.max_runner_up_ratio`` from the same
runs: an answer counts as verified at ratio r when it passed every other check (it is verified, or
its reason is the runner-up check's "ambiguous: ...") and ``runner_up_inliers <= r * num_inliers``.
(The checks after the runner-up one, collinear inliers, are then assumed to pass: they rarely fire.)

Usage::

    dfc eval ../shared/data/real/pairs.tsv --methods sc2,dfc --json > real.jsonl
    dfc eval LOWOVERLAP/pairs.tsv --methods sc2,dfc --json > crop.jsonl
    dfc eval SYNTH/3dlomatch/pairs.tsv --methods sc2,dfc --json > lo.jsonl
    python3 scripts/verified_calibration.py real.jsonl crop.jsonl lo.jsonl [--sweep]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict


def load(path: str) -> list[dict]:
    """The ``pair`` records of one JSON Lines file."""
    rows = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line.startswith("{"):
                continue
            msg = json.loads(line)
            if msg.get("type") == "pair":
                rows.append(msg["data"])
    return rows


def verified_at(row: dict, ratio: float | None) -> bool:
    """Whether ``row`` is verified, or would be at runner-up ratio ``ratio``."""
    if ratio is None:
        return bool(row["verified"])
    passed_others = row["verified"] or (row.get("reason") or "").startswith("ambiguous")
    return bool(passed_others and row["runner_up_inliers"] <= ratio * row["num_inliers"])


def score(rows: list[dict], ratio: float | None) -> tuple[int, int, int]:
    """(verified and right, verified, right)."""
    v = [r for r in rows if verified_at(r, ratio)]
    return sum(r["success"] for r in v), len(v), sum(r["success"] for r in rows)


def fmt(both: int, verified: int, right: int) -> str:
    p = f"{both / verified:.3f}" if verified else "-"
    r = f"{both / right:.3f}" if right else "-"
    return f"precision {p} ({both}/{verified}), recall {r} ({both}/{right})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="dfc eval --json outputs (JSON Lines)")
    parser.add_argument("--sweep", action="store_true", help="also try other max_runner_up_ratio values")
    args = parser.parse_args()
    sets = {path: load(path) for path in args.runs}
    methods = sorted({r["method"] for rows in sets.values() for r in rows})
    ratios: list[float | None] = [None]
    if args.sweep:
        ratios += [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.9, 1.0]
    for method in methods:
        for ratio in ratios:
            label = "as run" if ratio is None else f"ratio {ratio:.2f}"
            total = [0, 0, 0]
            print(f"{method} ({label})")
            for path, rows in sets.items():
                mine = [r for r in rows if r["method"] == method]
                if not mine:
                    continue
                s = score(mine, ratio)
                total = [a + b for a, b in zip(total, s)]
                by_dataset: dict[str, list[dict]] = defaultdict(list)
                for r in mine:
                    by_dataset[r["dataset"]].append(r)
                print(f"  {path}: {len(mine)} pairs, {fmt(*s)}")
                if len(by_dataset) > 1:
                    for name, rs in sorted(by_dataset.items()):
                        print(f"    {name}: {fmt(*score(rs, ratio))}")
            print(f"  together: {fmt(*total)}")


if __name__ == "__main__":
    main()
