"""One output schema: ``dfc register --json``, a ``dfc eval --json`` pair line and
``Registration.to_dict()`` on the demo pair with the same settings write the same registration
fields, under the same names, with the same values where the pipeline is deterministic."""

from __future__ import annotations

import json
import subprocess

import pytest

import dfc
from conftest import DEMO, SOURCE_PLY, TARGET_PLY, dfc_cli

# What each output adds around the registration's fields.
REGISTER_CONTEXT = {"source", "target"}
PAIR_CONTEXT = {"name", "dataset", "success", "gt"}


def records(*args: str) -> list[dict]:
    exe = dfc_cli()
    if exe is None or not exe.exists():
        pytest.skip("the dfc CLI is not built: run `cargo build --release -p dfc-cli` or set DFC_CLI")
    out = subprocess.run([str(exe), "--json", *args], capture_output=True, text=True, check=False)
    assert out.returncode in (0, 1), out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    assert all(set(line) == {"type", "data"} for line in lines), lines
    return lines


@pytest.fixture(scope="module")
def outputs(source, target):
    (register,) = records("register", str(SOURCE_PLY), str(TARGET_PLY), "--preset", "indoor",
                          "--method", "geometric")
    assert register["type"] == "registration"
    pairs = [r for r in records("eval", str(DEMO / "pairs.tsv"), "--methods", "geometric")
             if r["type"] == "pair"]
    assert len(pairs) == 1
    wheel = dfc.register(source, target, preset="indoor", method="geometric").to_dict()
    return register["data"], pairs[0]["data"], wheel


def test_the_same_field_names(outputs):
    register, pair, wheel = outputs
    assert set(register) - REGISTER_CONTEXT == set(wheel)
    assert set(pair) - PAIR_CONTEXT == set(wheel)
    # The CLI's timings also hold the time it took to read the files.
    assert set(register["timings_ms"]) == set(pair["timings_ms"]) == set(wheel["timings_ms"]) | {"load"}
    assert set(pair["gt"]) == {"re_deg", "te_m", "num_inliers"}


def test_the_same_values_where_deterministic(outputs):
    register, pair, wheel = outputs
    assert wheel["schema_version"] == register["schema_version"] == pair["schema_version"] == 1
    for key in sorted(set(wheel) - {"timings_ms"}):
        assert register[key] == wheel[key], key
        assert pair[key] == wheel[key], key
    assert pair["success"] and wheel["verified"] and wheel["method"] == "geometric"


def test_the_pickled_state_builds_on_to_dict(source, target):
    r = dfc.register(source, target, preset="indoor", method="geometric")
    _, (state,) = r.__reduce__()
    d = r.to_dict()
    assert {k: state[k] for k in d} == d
    assert set(state) - set(d) == {"inlier_mask", "correspondences_source", "correspondences_target",
                                   "correspondences_source_index", "correspondences_target_index"}
    assert type(r)._from_state(state) == r
    with pytest.raises(ValueError, match="schema_version"):
        type(r)._from_state({**state, "schema_version": 0})
