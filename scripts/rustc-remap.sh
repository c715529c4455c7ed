#!/bin/sh
# rustc wrapper (named by .cargo/config.toml): the same rustc, with the absolute folders a build
# machine puts into a binary (the cargo registry's sources, this checkout) remapped to short
# neutral prefixes, so panic locations in `target/release/dfc` and the wheel name no folder of the
# machine that built them. Cargo calls it as `rustc-remap.sh RUSTC ARGS...`. `trim-paths` does the
# same in cargo's profiles but is not stable in cargo 1.95. An explicit RUSTC_WRAPPER (sccache, or
# an empty one to switch this off, e.g. where no POSIX sh exists) takes precedence over the config.
# The flags go last: cargo may put another wrapper before rustc (clippy-driver, as
# `rustc-remap.sh clippy-driver RUSTC ARGS...`), which expects the rustc path right after it.
root="$(cd "$(dirname "$0")/.." && pwd -P)"
cargo_home="${CARGO_HOME:-$HOME/.cargo}"
exec "$@" --remap-path-prefix="$cargo_home=/cargo" --remap-path-prefix="$root=."
