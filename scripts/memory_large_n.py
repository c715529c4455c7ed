#!/usr/bin/env python3
"""Peak memory and time of ``dfc solve`` on N random correspondences (issue 14, item 3).

The correspondences: N pairs of points in a 10 m cube, the first 5 % of them following one rigid
pose (a rotation of 0.5 rad about (1, 2, 3) and a translation of (1, -2, 0.5) m), the rest pairing
independent random points; written as an (N, 6) float32 ``.npy`` (standard library only: no numpy).
Each method then runs as its own process; its peak resident memory is the kernel's maximum RSS of
that process (``os.wait4``'s resource usage).

The run fails (exit 1) when a solve exceeds ``--limit-mb``, does not exit 0, or misses the pose
(rotation error above 1 degree). Method ``sc2`` takes at most 32768 correspondences (its bit
matrix is N^2 / 8 bytes, 128 MB there); above that ``dfc solve`` refuses with exit 2, so it is
measured at its limit.

Usage (from the repository root, after ``cargo build --release --locked -p dfc-cli``)::

    python3 scripts/memory_large_n.py --n 32768 --methods sc2,geometric --limit-mb 500
    python3 scripts/memory_large_n.py --n 1000000 --methods geometric --limit-mb 500
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile
import time

AXIS = (1.0, 2.0, 3.0)
ANGLE_RAD = 0.5
TRANSLATION_M = (1.0, -2.0, 0.5)
INLIER_FRACTION = 0.05


def rotation() -> list[list[float]]:
    """Rodrigues' rotation of ``ANGLE_RAD`` about ``AXIS``."""
    n = math.sqrt(sum(a * a for a in AXIS))
    x, y, z = (a / n for a in AXIS)
    c, s = math.cos(ANGLE_RAD), math.sin(ANGLE_RAD)
    t = 1.0 - c
    return [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]


def write_npy(path: str, n: int, seed: int) -> None:
    """The (n, 6) float32 correspondences described in the module docstring."""
    rng = random.Random(seed)
    r = rotation()
    inliers = int(n * INLIER_FRACTION)
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, 6), }" % n
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    pack = struct.Struct("<6f").pack
    with open(path, "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
        rows = []
        for i in range(n):
            p = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5))
            if i < inliers:
                q = tuple(sum(r[k][j] * p[j] for j in range(3)) + TRANSLATION_M[k] for k in range(3))
            else:
                q = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5))
            rows.append(pack(*p, *q))
            if len(rows) == 65536:
                f.write(b"".join(rows))
                rows.clear()
        f.write(b"".join(rows))


def rotation_error_deg(t: list[list[float]]) -> float:
    r = rotation()
    # trace(R_est^T R_true)
    tr = sum(t[i][j] * r[i][j] for i in range(3) for j in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="1000000", help="comma-separated correspondence counts, ascending")
    ap.add_argument("--methods", default="sc2,geometric")
    ap.add_argument("--limit-mb", type=float, default=500.0)
    ap.add_argument("--dfc", default="target/release/dfc")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    failed = False
    print("| N | method | peak memory | time | inliers | RE |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(v) for v in args.n.split(",")):
            path = os.path.join(tmp, f"c{n}.npy")
            write_npy(path, n, args.seed)
            for method in args.methods.split(","):
                cmd = [args.dfc, "--threads", str(args.threads), "solve", path,
                       "--inlier-threshold-m", "0.1", "--method", method, "--json"]
                with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
                    start = time.monotonic()
                    child = subprocess.Popen(cmd, stdout=out, stderr=err)
                    _, status, usage = os.wait4(child.pid, 0)
                    child.returncode = os.waitstatus_to_exitcode(status)
                    seconds = time.monotonic() - start
                    out.seek(0)
                    err.seek(0)
                    stdout, stderr = out.read().decode(), err.read().decode()
                peak_mb = usage.ru_maxrss / 1024.0  # kilobytes on Linux
                if child.returncode != 0:
                    print(f"{method} at N={n}: exit {child.returncode}: {stderr.strip()}", file=sys.stderr)
                    failed = True
                    continue
                data = json.loads(stdout)["data"]
                re_deg = rotation_error_deg(data["target_from_source"])
                print(f"| {n} | {method} | {peak_mb:.0f} MB | {seconds:.1f} s | {data['num_inliers']} | {re_deg:.3f} deg |")
                if peak_mb > args.limit_mb or re_deg > 1.0:
                    failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
