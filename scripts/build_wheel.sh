#!/usr/bin/env bash
# Builds the Python wheel of dfc (crates/dfc-py; distribution `dfc-registration`, import name `dfc`)
# as users install it: a release build, abi3 (one wheel for CPython 3.9 and later), manylinux2014
# (glibc 2.17 or later). Two steps:
#
# 1. `maturin sdist`: the source distribution, with the shipped models and both license texts.
# 2. The wheel, built from that sdist unpacked (as `pip install` from an sdist would), so a wheel
#    that builds shows the sdist complete. maturin links it with zig, so the tag does not depend on
#    this machine's glibc, and checks the linked symbol versions against the manylinux policy
#    (auditwheel's rule) before it writes the wheel.
#
# The tools (crates/dfc-py/requirements-build.txt: maturin, ziglang) come from PyPI into the
# virtual environment .venv at the repository root; cargo fetches the crates from crates.io;
# nothing else is downloaded. Needs cargo (Rust, the `rust-version` of Cargo.toml or later) on PATH.
#
#   scripts/build_wheel.sh                    # -> target/wheels/dfc_registration-*.whl and .tar.gz
#   WHEELS=DIR PYTHON=python3.12 scripts/build_wheel.sh
#
# Prints the wheel's path on its last line. The build uses the repository's target/ folder, so a
# second build only recompiles dfc-core and dfc-py (BENCHMARKS.md, "Building the wheel").
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
WHEELS=${WHEELS:-target/wheels}
case "$WHEELS" in /*) ;; *) WHEELS="$ROOT/$WHEELS" ;; esac

if ! command -v cargo >/dev/null; then
    # maturin would otherwise download a Rust toolchain by itself.
    echo "build_wheel.sh: cargo not found on PATH; install Rust $(sed -n 's/^rust-version = "\(.*\)"/\1/p' Cargo.toml) or later (rustup)" >&2
    exit 2
fi
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
VPY="$ROOT/$VENV/bin/python"
"$VPY" -m pip install --quiet --disable-pip-version-check -r crates/dfc-py/requirements-build.txt
# maturin finds zig as `python -m ziglang` of the first python on PATH.
export PATH="$ROOT/$VENV/bin:$PATH"

mkdir -p "$WHEELS"
rm -f "$WHEELS"/dfc_registration-*
"$VPY" -m maturin sdist -m crates/dfc-py/Cargo.toml -o "$WHEELS"
SDIST=$(ls "$WHEELS"/dfc_registration-*.tar.gz)

UNPACKED="$ROOT/target/sdist"
rm -rf "$UNPACKED"
mkdir -p "$UNPACKED"
tar -xzf "$SDIST" -C "$UNPACKED"
cd "$UNPACKED"/dfc_registration-*/
# Not --locked: the sdist's Cargo.lock is the workspace's, with the entries of the crates it leaves
# out (dfc-cli, dfc-synth, the tests); cargo drops those and keeps every other version, which the
# check after the build confirms.
CARGO_TARGET_DIR="$ROOT/target" "$VPY" -m maturin build --release -i "$VPY" -o "$WHEELS" \
    --zig --target "$(uname -m)-unknown-linux-gnu" --compatibility manylinux2014
pairs() { awk '/^name = /{n=$3} /^version = /{print n, $3}' "$1" | sort -u; }
CHANGED=$(comm -13 <(pairs "$ROOT/Cargo.lock") <(pairs Cargo.lock))
if [ -n "$CHANGED" ]; then
    echo "build_wheel.sh: the wheel was built with crate versions that Cargo.lock does not pin:" >&2
    echo "$CHANGED" >&2
    exit 1
fi
ls "$WHEELS"/dfc_registration-*-manylinux*.whl
