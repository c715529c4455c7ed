"""The source distribution is complete: it holds the shipped models and both license texts, the
wheel built from it (scripts/build_wheel.sh builds every wheel that way) runs method 'dfc' with
its embedded model, and a build without a model fails, naming the file."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

from conftest import REPO

SHIPPED = ["models/dfc_indoor.onnx", "models/dfc_outdoor.onnx", "LICENSE-MIT", "LICENSE-APACHE"]


@pytest.fixture(scope="module")
def sdist(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sdist")
    subprocess.run(
        [sys.executable, "-m", "maturin", "sdist", "-m", str(REPO / "crates/dfc-py/Cargo.toml"), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    (archive,) = out.glob("dfc_registration-*.tar.gz")
    return archive


def test_the_sdist_holds_the_models_and_the_licenses(sdist):
    with tarfile.open(sdist) as tar:
        top = tar.getnames()[0].split("/")[0]
        for name in SHIPPED:
            member = tar.extractfile(f"{top}/{name}")
            assert member is not None, name
            assert member.read() == (REPO / name).read_bytes(), name
        # One copy of each model: not a second one inside crates/dfc-py.
        assert [n for n in tar.getnames() if n.endswith(".onnx")] == [f"{top}/{n}" for n in SHIPPED[:2]]


def wheel() -> Path:
    path = os.environ.get("DFC_WHEEL")
    if not path:
        pytest.skip("DFC_WHEEL is not set (scripts/test_python.sh sets it to the wheel scripts/build_wheel.sh built)")
    return Path(path)


def test_the_wheel_holds_the_licenses_and_no_model_files():
    with zipfile.ZipFile(wheel()) as whl:
        names = whl.namelist()
    dist_info = next(n.split("/")[0] for n in names if n.split("/")[0].endswith(".dist-info"))
    for name in ("LICENSE-MIT", "LICENSE-APACHE"):
        assert f"{dist_info}/licenses/{name}" in names, names
    assert not [n for n in names if n.endswith(".onnx")], "the models are embedded in the extension module"
    assert "dfc/__main__.py" in names and "dfc/_dfc.pyi" in names and "dfc/py.typed" in names


def test_the_wheel_built_from_the_sdist_runs_method_dfc(tmp_path):
    pytest.importorskip("onnxruntime", reason="method 'dfc' needs onnxruntime (the wheel's `learned` extra)")
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-deps",
         "--target", str(site), str(wheel())],
        check=True,
    )
    code = f"""
import dfc, numpy as np
assert dfc.__file__.startswith({str(site)!r}), dfc.__file__
s = dfc.read_ply({str(REPO / "tests/data/demo/cloud_bin_1.ply")!r})
t = dfc.read_ply({str(REPO / "tests/data/demo/cloud_bin_0.ply")!r})
r = dfc.register(s, t, preset="indoor", method="dfc")
gt = np.loadtxt({str(REPO / "tests/data/demo/gt.txt")!r}).reshape(4, 4)
print(r.method, r.verified, float(np.linalg.norm(r.target_from_source[:3, 3] - gt[:3, 3])))
"""
    # Nothing points at the repository: the model must be the one embedded in the module (the
    # interpreter's executable lies outside the checkout, so it is not found from there either).
    env = {k: v for k, v in os.environ.items() if k not in ("DFC_MODEL_DIR", "CARGO_MANIFEST_DIR", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    method, verified, te_m = out.stdout.split()
    assert (method, verified) == ("dfc", "True") and float(te_m) < 0.1, out.stdout


def test_a_build_without_a_model_fails_naming_it(sdist, tmp_path):
    # Unpacked in one fixed folder of target/: cargo keys the build script's output by the
    # source path, so a fixed path leaves one small build folder, not one per run.
    unpacked = REPO / "target" / "sdist-without-model"
    shutil.rmtree(unpacked, ignore_errors=True)
    unpacked.mkdir(parents=True)
    with tarfile.open(sdist) as tar:
        if hasattr(tarfile, "data_filter"):
            tar.extractall(unpacked, filter="data")
        else:  # Python before 3.9.17 / 3.10.12 / 3.11.4
            tar.extractall(unpacked)
    (tree,) = unpacked.glob("dfc_registration-*")
    (tree / "models" / "dfc_outdoor.onnx").unlink()
    # The arguments and target folder of scripts/build_wheel.sh: the dependencies are already
    # built there, so only dfc-core's build script runs before it fails.
    env = dict(os.environ, CARGO_TARGET_DIR=str(REPO / "target"), PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    out = subprocess.run(
        [sys.executable, "-m", "maturin", "build", "--release", "-i", sys.executable, "-o", str(tmp_path / "wheels"),
         "--zig", "--target", f"{platform.machine()}-unknown-linux-gnu", "--compatibility", "manylinux2014"],
        cwd=tree, env=env, capture_output=True, text=True, timeout=1200,
    )
    shutil.rmtree(unpacked, ignore_errors=True)
    assert out.returncode != 0
    assert "the shipped model" in out.stderr and "dfc_outdoor.onnx is missing" in out.stderr, out.stderr[-3000:]
    assert not list((tmp_path / "wheels").glob("*.whl"))
