"""`python -m dfc`: runs the dfc program found in $DFC_CLI, on PATH or beside the interpreter, with
its output and exit code; without one, says where it looked and how to get it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import SOURCE_PLY, dfc_cli


def run_module(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dfc", *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=120
    )


def bare_env(path: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "DFC_CLI"}
    env["PATH"] = path
    return env


@pytest.fixture()
def cli() -> Path:
    exe = dfc_cli()
    if exe is None:
        pytest.skip("the dfc CLI is not built (scripts/test_python.sh builds it and sets DFC_CLI)")
    return exe


def test_it_runs_the_program_in_dfc_cli_with_its_output_and_exit_code(cli, tmp_path):
    env = bare_env(str(tmp_path))
    env["DFC_CLI"] = str(cli)
    config = run_module(["config", "--preset", "indoor"], env, tmp_path)
    direct = subprocess.run([str(cli), "config", "--preset", "indoor"], capture_output=True, text=True, check=True)
    assert config.returncode == 0, config.stderr
    assert config.stdout == direct.stdout and "[solver]" in config.stdout
    missing = run_module(["register", str(SOURCE_PLY), str(tmp_path / "missing.ply")], env, tmp_path)
    assert missing.returncode == 2
    assert "missing.ply" in missing.stderr


def test_it_finds_the_program_on_path(cli, tmp_path):
    (tmp_path / "dfc").symlink_to(cli)
    out = run_module(["--version"], bare_env(str(tmp_path)), tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("dfc ")


def test_without_a_program_it_says_where_it_looked_and_how_to_get_it(tmp_path):
    if (Path(sys.executable).parent / "dfc").exists():
        pytest.skip("a dfc program is installed beside this interpreter")
    out = run_module(["register", "a.ply", "b.ply"], bare_env(str(tmp_path)), tmp_path)
    assert out.returncode == 2
    assert out.stdout == ""
    assert "the dfc command-line program was not found (tried: PATH; beside the Python interpreter" in out.stderr
    assert "cargo install --path crates/dfc-cli" in out.stderr
