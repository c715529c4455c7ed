#!/usr/bin/env bash
# Builds the dfc Python wheel (crates/dfc-py) as users get it (scripts/build_wheel.sh: from the
# sdist, manylinux2014, abi3), installs it into the virtual environment .venv at the repository
# root, then runs its pytest suite and the stub check (mypy.stubtest). Needs Rust and python3
# (3.9 or later) with network access to PyPI and crates.io the first time.
#
#   scripts/test_python.sh            # from any directory
#   PYTHON=python3.12 scripts/test_python.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

PYTHON=${PYTHON:-python3}
VENV=.venv
WHEELS=target/wheels

if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
VPY="$ROOT/$VENV/bin/python"
"$VPY" -m pip install --quiet --disable-pip-version-check -r crates/dfc-py/requirements-dev.txt

# The CLI, for the test that compares the Python result with the CLI's on the same settings.
cargo build --release --locked -p dfc-cli

# The wheel itself, installed as a user would install it.
WHEELS="$WHEELS" VENV="$VENV" PYTHON="$PYTHON" scripts/build_wheel.sh
WHEEL=$(ls "$ROOT/$WHEELS"/dfc_registration-*-manylinux*.whl)
# The distribution was called `dfc` before (a name PyPI gives another project): a venv made then
# holds it, with the same `dfc` package folder.
"$VPY" -m pip uninstall --quiet --disable-pip-version-check --yes dfc 2>/dev/null || true
"$VPY" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$WHEEL"

# Run from the tests folder's parent so that `dfc` is the installed wheel, not the source tree.
cd crates/dfc-py
PYTHONDONTWRITEBYTECODE=1 DFC_CLI="$ROOT/target/release/dfc" DFC_WHEEL="$WHEEL" "$VPY" -m pytest tests -q -p no:cacheprovider
# The stubs against the compiled module; run in target/ so that mypy's cache lands there.
cd "$ROOT/target"
"$VPY" -m mypy.stubtest dfc --allowlist "$ROOT/crates/dfc-py/stubtest-allowlist.txt"
