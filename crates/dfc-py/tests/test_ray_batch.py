"""examples/ray_batch.py on a local Ray cluster of two CPUs (issue 17): the manifest's pairs
sharded over Ray tasks that run register_many, the records in manifest order, each the
registration register_many gives in-process, and a second run skipping them all. Ray is a test
dependency only (requirements-dev.txt); without it the test is skipped."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

import dfc
from conftest import REPO

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install ray): the Ray example is not tested")

DATA = REPO / "tests" / "data"


@pytest.fixture(scope="module")
def ray_batch():
    spec = importlib.util.spec_from_file_location("ray_batch", REPO / "examples" / "ray_batch.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["ray_batch"] = module
    spec.loader.exec_module(module)
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=100 * 1024 * 1024,
             log_to_driver=False, configure_logging=False)
    yield module
    ray.shutdown()
    del sys.modules["ray_batch"]


@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::ResourceWarning")
def test_ray_batch_shards_a_manifest_over_a_local_cluster(ray_batch, tmp_path):
    fragments = [DATA / "demo" / "cloud_bin_0.ply", DATA / "demo" / "cloud_bin_1.ply",
                 DATA / "multiway" / "redkitchen4" / "cloud_bin_4.ply",
                 DATA / "multiway" / "redkitchen4" / "cloud_bin_10.ply"]
    pairs = [(1, 0), (2, 0), (3, 1), (2, 1), (3, 0)]
    manifest = tmp_path / "pairs.tsv"
    lines = ["name\tsource\ttarget\tvoxel_m"]
    lines += [f"p{s}_{t}\t{fragments[s]}\t{fragments[t]}\t0.05" for s, t in pairs]
    manifest.write_text("\n".join(lines) + "\n")
    out = tmp_path / "results.jsonl"

    summary = ray_batch.run(manifest, out, workers=2)
    assert summary["registered"] == 5 and summary["skipped"] == 0 and summary["shards"] > 1, summary
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["data"]["name"] for r in records] == [f"p{s}_{t}" for s, t in pairs]
    local = dfc.register_many([(fragments[s], fragments[t]) for s, t in pairs], voxel_size_m=0.05,
                              inlier_threshold_m=0.1)
    for r, want in zip(records, local):
        got = {k: v for k, v in r["data"].items() if k not in ("name", "dataset", "source", "target", "timings_ms")}
        expected = {k: v for k, v in want.to_dict().items() if k != "timings_ms"}
        assert got == expected, r["data"]["name"]
    assert records[0]["data"]["verified"]

    again = ray_batch.run(manifest, out, workers=2)
    assert again["registered"] == 0 and again["skipped"] == 5, again
    assert len(out.read_text().splitlines()) == 5
