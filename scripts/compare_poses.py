#!/usr/bin/env python3
"""Whether two dfc builds give the same poses, bit for bit, on the same manifest.

Runs ``BINARY register SOURCE TARGET --json --voxel-size-m V --method M`` for every pair of a
``pairs.tsv`` manifest (V: the row's ``voxel_m``, so the inlier threshold is 2 V, as ``dfc eval``
uses) with each of the two binaries, or reads two ``dfc eval --json`` outputs already made, and
compares ``target_from_source`` of every (pair, method): prints the pairs that differ with the
largest entry difference, and a summary line. Exit code 0 when every pose is identical, 1
otherwise. (``register`` works with builds whose ``eval`` does not print poses.)

Usage::

    python3 scripts/compare_poses.py --manifest tests/data/demo/pairs.tsv --methods geometric,sc2 \\
        OLD_BINARY NEW_BINARY
    python3 scripts/compare_poses.py old.jsonl new.jsonl
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def records(source: str, manifest: str | None, methods: str) -> dict[tuple[str, str], list[list[float]]]:
    """(pair, method) -> pose, from a JSON Lines file or by running a dfc binary."""
    if manifest is not None:
        return registered(source, manifest, methods)
    with open(source, encoding="utf-8") as f:
        lines = f.read().splitlines()
    poses = {}
    for line in lines:
        if not line.startswith("{"):
            continue
        msg = json.loads(line)
        if msg.get("type") == "pair":
            d = msg["data"]
            poses[(d["name"], d["method"])] = d["target_from_source"]
    return poses


def registered(binary: str, manifest: str, methods: str) -> dict[tuple[str, str], list[list[float]]]:
    """(pair, method) -> pose from ``binary register`` on every row of ``manifest``."""
    import os

    base = os.path.dirname(os.path.abspath(manifest))
    poses = {}
    with open(manifest, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split("\t")
        for line in f:
            if not line.strip():
                continue
            row = dict(zip(header, line.rstrip("\n").split("\t")))
            for method in methods.split(","):
                cmd = [binary, "--json", "register", os.path.join(base, row["source"]),
                       os.path.join(base, row["target"]), "--voxel-size-m", row["voxel_m"], "--method", method]
                out = subprocess.run(cmd, capture_output=True, text=True, check=False)
                if out.returncode not in (0, 1):
                    sys.exit(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr.strip()}")
                msg = json.loads(out.stdout)
                # A {type, data} record; builds before the report schema printed the data alone.
                poses[(row["name"], method)] = msg.get("data", msg)["target_from_source"]
    return poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", help="a dfc binary, or a dfc eval --json output without --manifest")
    parser.add_argument("new", help="the same, for the build to compare")
    parser.add_argument("--manifest", help="run both binaries on this manifest")
    parser.add_argument("--methods", default="geometric,sc2", help="methods to run (default: geometric,sc2)")
    args = parser.parse_args()
    old = records(args.old, args.manifest, args.methods)
    new = records(args.new, args.manifest, args.methods)
    keys = sorted(set(old) | set(new))
    differ = 0
    for key in keys:
        a, b = old.get(key), new.get(key)
        if a is None or b is None:
            print(f"{key[0]} {key[1]}: only in {'new' if a is None else 'old'}")
            differ += 1
            continue
        worst = max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra, rb))
        if worst != 0.0:
            print(f"{key[0]} {key[1]}: differs, largest entry difference {worst:.3e}")
            differ += 1
    print(f"{len(keys) - differ} of {len(keys)} poses identical bit for bit")
    sys.exit(0 if differ == 0 else 1)


if __name__ == "__main__":
    main()
