"""Batch registration past one machine: the pairs of a manifest, sharded over Ray tasks.

The manifest is a ``pairs.tsv`` as ``dfc batch`` reads it (tab-separated, a header naming at
least ``name``, ``source`` and ``target``; ``dataset`` and ``voxel_m`` are used when present,
the other columns ignored; paths relative to the manifest). The pairs are cut into shards of
consecutive rows (the rows of one scene usually share clouds, and a shard describes each of its
clouds once); each shard is one Ray task that runs ``dfc.Registrar.register_many`` with one
thread (the ``Registrar`` travels to the task pickled: it pickles as its configuration). The
records come back in manifest order into one JSON Lines file, one ``pair`` record per pair:
``name``, ``dataset``, ``source``, ``target`` and the registration's fields (those of ``dfc
batch``'s records without the ground-truth scoring). Pairs the file already has are skipped, as
``dfc batch --out`` does.

One machine (Ray starts a local cluster of ``--workers`` CPUs)::

    pip install ray ./crates/dfc-py
    python examples/ray_batch.py ../data/pairs.tsv --out results.jsonl --workers 2

Many machines: start a Ray cluster (``ray start --head`` on one node, ``ray start
--address=HEAD_IP:6379`` on the others), install dfc on every node, make the clouds readable
under the same absolute paths on every node (a shared file system), and run the script on a
node of the cluster with ``--address auto``: each task then runs wherever Ray places it, and
``--workers`` only sets the number of shards (four per worker). A pair's voxel is its
``voxel_m`` (tau twice that, as ``dfc eval``) unless ``--voxel-size-m`` is given, else the
preset's, else chosen from the clouds.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any, Optional

import dfc

try:
    import ray
except ImportError:  # the module imports without Ray; running it needs Ray
    ray = None


def read_manifest(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``pairs.tsv``: ``name``, ``source``, ``target`` (absolute paths), and
    ``dataset`` and ``voxel_m`` (None where the column is absent)."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f, delimiter="\t") if r and not (r.get("name") or "").startswith("#")]
    if rows and not {"name", "source", "target"} <= set(rows[0]):
        raise ValueError(f"the header needs the columns name, source and target: {path}")
    base = path.resolve().parent
    return [
        {
            "name": r["name"].strip(),
            "dataset": (r.get("dataset") or "").strip() or None,
            "source": str(base / r["source"].strip()),
            "target": str(base / r["target"].strip()),
            "voxel_m": float(r["voxel_m"]) if r.get("voxel_m") else None,
        }
        for r in rows
    ]


def read_done(out: Path) -> set[str]:
    """Names of the pairs ``out`` already has a ``pair`` record of; an incomplete last line (an
    interrupted run) is cut off the file, so its pair is redone."""
    if not out.exists():
        return set()
    data = out.read_bytes()
    complete = data.rfind(b"\n") + 1
    if complete < len(data):
        with open(out, "r+b") as f:
            f.truncate(complete)
    done = set()
    for line in data[:complete].decode().splitlines():
        if line.strip():
            record = json.loads(line)
            if record.get("type") == "pair":
                done.add(record["data"]["name"])
    return done


def register_shard(registrar: dfc.Registrar, shard: list[dict[str, Any]]) -> list[str]:
    """One Ray task: the shard's pairs with ``register_many`` on one thread, as JSON lines."""
    results = registrar.register_many([(p["source"], p["target"]) for p in shard], threads=1)
    lines = []
    for p, r in zip(shard, results):
        data = {"name": p["name"], "dataset": p["dataset"], "source": p["source"], "target": p["target"]}
        data.update(r.to_dict())
        lines.append(json.dumps({"type": "pair", "data": data}))
    return lines


def shards_of(
    pairs: list[dict[str, Any]], workers: int, preset: Optional[str], voxel_size_m: Optional[float],
    method: Optional[str],
) -> list[tuple[dfc.Registrar, list[dict[str, Any]]]]:
    """Consecutive runs of pairs with one configuration, cut into about four shards per worker."""
    def config_of(p: dict[str, Any]) -> dfc.Config:
        if voxel_size_m is None and p["voxel_m"] is not None:
            v = p["voxel_m"]
            return dfc.Config(preset=preset, voxel_size_m=v, inlier_threshold_m=2.0 * v, method=method)
        return dfc.Config(preset=preset, voxel_size_m=voxel_size_m, method=method)

    size = max(1, -(-len(pairs) // (4 * workers)))
    shards: list[tuple[dfc.Registrar, list[dict[str, Any]]]] = []
    for p in pairs:
        c = config_of(p)
        if shards and shards[-1][0].config == c and len(shards[-1][1]) < size:
            shards[-1][1].append(p)
        else:
            shards.append((dfc.Registrar(c), [p]))
    return shards


def run(
    manifest: Path, out: Path, *, workers: int = 1, preset: Optional[str] = None,
    voxel_size_m: Optional[float] = None, method: Optional[str] = None,
) -> dict[str, Any]:
    """Registers the manifest's pairs not yet in ``out`` on the running Ray cluster (``ray.init``
    must have been called) and appends their records; returns counts and pairs per second."""
    if ray is None:
        raise RuntimeError("examples/ray_batch.py needs Ray: pip install ray")
    if __name__ != "__main__" and __name__ in sys.modules:
        # Imported (by a test): Ray's workers cannot import this file by name, so its functions
        # travel by value, as a script's do.
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    pairs = read_manifest(manifest)
    done = read_done(out)
    todo = [p for p in pairs if p["name"] not in done]
    t0 = time.perf_counter()
    task = ray.remote(num_cpus=1)(register_shard)
    refs = [task.remote(r, shard) for r, shard in shards_of(todo, workers, preset, voxel_size_m, method)]
    with open(out, "a") as f:
        for ref in refs:  # in manifest order; the later shards run meanwhile
            for line in ray.get(ref):
                f.write(line + "\n")
            f.flush()
    wall_s = time.perf_counter() - t0
    return {
        "pairs": len(pairs),
        "skipped": len(pairs) - len(todo),
        "registered": len(todo),
        "shards": len(refs),
        "wall_s": wall_s,
        "pairs_per_second": len(todo) / wall_s if todo and wall_s > 0 else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("manifest", type=Path, help="a pairs.tsv (name, source, target; dataset, voxel_m optional)")
    ap.add_argument("--out", type=Path, required=True, help="JSON Lines results (appended; pairs in it are skipped)")
    ap.add_argument("--workers", type=int, default=1, help="CPUs of the local cluster (with --address: sets the shard count)")
    ap.add_argument("--address", default=None, help="an existing Ray cluster ('auto' on one of its nodes)")
    ap.add_argument("--preset", choices=["indoor", "outdoor", "object"])
    ap.add_argument("--voxel-size-m", type=float)
    ap.add_argument("--method", choices=["sc2", "geometric", "ransac", "dfc"])
    args = ap.parse_args()
    if ray is None:
        sys.exit("examples/ray_batch.py needs Ray: pip install ray")
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.workers, include_dashboard=False)
    summary = run(args.manifest, args.out, workers=args.workers, preset=args.preset,
                  voxel_size_m=args.voxel_size_m, method=args.method)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
