#!/usr/bin/env bash
# The fixed synthetic benchmark of dfc: 200 3DMatch-like, 200 3DLoMatch-like, 100 KITTI-like
# and 50 object pairs, made by `dfc synth` (byte-identical for the same dfc version), then
# evaluated with every method. Usage: benchmarks/make_synthetic.sh [OUT_DIR] (default synth-bench).
# Needs about 800 MB of disk; generation took 12.5 minutes and evaluation about 15 on 2 busy cores.
set -euo pipefail
OUT="${1:-synth-bench}"
cd "$(dirname "$0")/.."
cargo build --release --locked -p dfc-cli
DFC=target/release/dfc

$DFC synth --kind indoor  --pairs 200 --overlap 0.3-1   --seed 1 --out "$OUT/3dmatch"
$DFC synth --kind indoor  --pairs 200 --overlap 0.1-0.3 --seed 2 --out "$OUT/3dlomatch"
$DFC synth --kind outdoor --pairs 100                   --seed 3 --out "$OUT/kitti"
$DFC synth --kind object  --pairs 50                    --seed 4 --out "$OUT/object"

# Realism statistics (the table in crates/dfc-synth/README.md).
if [[ "${STATS:-1}" == 1 ]]; then
  for set in 3dmatch 3dlomatch kitti object; do
    $DFC synth --stats "$OUT/$set/pairs.tsv" > "$OUT/$set/stats.tsv"
    tail -n 1 "$OUT/$set/stats.tsv"
  done
fi

# Recall of every method (the table in benchmarks/README.md).
if [[ "${EVAL:-1}" == 1 ]]; then
  for set in 3dmatch 3dlomatch kitti object; do
    $DFC eval "$OUT/$set/pairs.tsv" --methods geometric,ransac --json > "$OUT/$set/eval.jsonl" || true
    grep '"type":"summary"' "$OUT/$set/eval.jsonl"
  done
fi
