#!/usr/bin/env bash
# The synthetic multiway sequence of dfc: 20 ICL-NUIM-like fragments of one generated room with
# exact poses, made by `dfc synth --kind indoor --sequence` (byte-identical for the same dfc
# version). Usage: benchmarks/make_sequence.sh [OUT_DIR] (default synth-sequence); SEED=S picks
# another walk (default 1). Writes OUT_DIR/sequence.tsv, OUT_DIR/overlaps.tsv and
# OUT_DIR/clouds/frag_*.ply: about 9 MB, a few seconds.
set -euo pipefail
OUT="${1:-synth-sequence}"
SEED="${SEED:-1}"
cd "$(dirname "$0")/.."
cargo build --release --locked -p dfc-cli
target/release/dfc synth --kind indoor --sequence 20 --frames-per-fragment 15 --seed "$SEED" --out "$OUT"
