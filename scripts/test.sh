#!/usr/bin/env bash
# The whole test suite, as the README gives it and .ci/run runs it: fetch the ONNX Runtime library
# (from the onnxruntime wheel on PyPI, once), the formatting check, clippy and rustdoc with
# warnings denied (the workspace lints in Cargo.toml, clippy.toml), the Rust tests of every crate,
# and a build of the criterion benches so they keep compiling.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/fetch_onnxruntime.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked
cargo test --workspace --locked
cargo bench --workspace --locked --no-run
if [ -x scripts/test_python.sh ]; then
  scripts/test_python.sh
fi
