"""dfc.register_many and Registrar.register_many (issue 17): every pair as register gives it
alone, arrays or paths, the GIL released, checked arguments."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import dfc
from conftest import REPO, SOURCE_PLY, TARGET_PLY, ticks_during

FRAGMENT_4 = REPO / "tests" / "data" / "multiway" / "redkitchen4" / "cloud_bin_4.ply"


def test_register_many_gives_each_pair_what_register_gives_it(source, target):
    other = dfc.read_cloud(FRAGMENT_4)
    pairs = [(source, target), (other, target), (SOURCE_PLY, str(TARGET_PLY)), (target, source)]
    many = dfc.register_many(pairs, preset="indoor")
    assert len(many) == 4 and all(isinstance(r, dfc.Registration) for r in many)
    alone = [dfc.register(s, t, preset="indoor") for s, t in [(source, target), (other, target), (source, target),
                                                                (target, source)]]
    for k, (a, b) in enumerate(zip(many, alone)):
        assert a == b, k
        np.testing.assert_array_equal(a.target_from_source, b.target_from_source)
    assert many[0].verified
    # A file and the array read from it give the same registration.
    assert many[2] == many[0]


def test_registrar_register_many_pickles_and_ignores_the_thread_count(source, target):
    registrar = dfc.Registrar(dfc.Config(preset="indoor"))
    pairs = [(SOURCE_PLY, TARGET_PLY), (TARGET_PLY, FRAGMENT_4)]
    one = registrar.register_many(pairs, threads=1)
    back = pickle.loads(pickle.dumps(registrar))
    two = back.register_many(pairs, threads=2)
    assert one == two
    assert [r.to_dict()["target_from_source"] for r in one] == [r.to_dict()["target_from_source"] for r in two]


def test_register_many_releases_the_gil(source, target):
    many, call_s, during = ticks_during(lambda: dfc.register_many([(source, target)] * 2, preset="indoor"))
    assert many[0].verified and many[0] == many[1]
    assert call_s > 0.02
    assert during > 10_000, f"{during} ticks in {call_s:.3f} s"


def test_register_many_checks_its_arguments(source, target, tmp_path):
    assert dfc.register_many([]) == []
    with pytest.raises(ValueError, match="`pairs` must be a sequence of"):
        dfc.register_many("pairs.tsv")
    with pytest.raises(ValueError, match=r"`pairs\[1\]` must be a \(source, target\) pair"):
        dfc.register_many([(source, target), (source, target, target)])
    with pytest.raises(ValueError, match=r"`pairs\[0\]\[1\]`"):
        dfc.register_many([(source, np.zeros((5, 2)))])
    with pytest.raises(FileNotFoundError) as e:
        dfc.register_many([(source, target), (tmp_path / "missing.ply", TARGET_PLY)], preset="indoor")
    assert e.value.filename.endswith("missing.ply")
    with pytest.raises(ValueError, match="threads"):
        dfc.register_many([(source, target)], threads=0)
