#!/usr/bin/env bash
# The cropped-real low-overlap benchmark of dfc: every real pair of MANIFEST cut into pairs with
# 10-30 % overlap (plane cuts, view cones, partial sweeps; the source moved by a random rigid
# motion, the ground truth kept exact), by `dfc synth --from-real` (byte-identical for the same dfc
# version and seed, whatever the thread count), then its realism statistics and the recall of dfc.
# Usage: benchmarks/make_lowoverlap.sh [MANIFEST] [OUT_DIR]
#   MANIFEST defaults to ../shared/data/real/pairs.tsv (6 3DMatch redkitchen pairs, 1 KITTI pair,
#   9 bunny pairs: 6 + 6 + 2 crops each, 60 pairs); OUT_DIR to bench-out/lowoverlap (git-ignored).
# About 21 MB of PLY files (the clouds are voxelised at half the row's voxel_m before cropping);
# generation takes about a second, evaluation a few minutes on 2 cores.
# STATS=0 or EVAL=0 skip those steps; METHODS overrides the evaluated methods.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
MANIFEST="$(realpath -m "${1:-$ROOT/../shared/data/real/pairs.tsv}")"
OUT="$(realpath -m "${2:-$ROOT/bench-out/lowoverlap}")"
METHODS="${METHODS:-sc2,dfc,geometric}"
cd "$ROOT"
cargo build --release --locked -p dfc-cli
DFC=target/release/dfc

$DFC synth --from-real "$MANIFEST" --crops-per-pair 4 --dataset-crops 3dmatch=6,kitti=6,object=2 \
  --overlap 0.1-0.3 --seed 5 --out "$OUT"

# Realism statistics: points, density, overlap, FPFH inlier ratio under the ground truth.
if [[ "${STATS:-1}" == 1 ]]; then
  $DFC synth --stats "$OUT/pairs.tsv" > "$OUT/stats.tsv"
  grep '^#' "$OUT/stats.tsv"
fi

# Recall (the table in benchmarks/README.md). dfc exits 1 when a pair fails: keep going.
if [[ "${EVAL:-1}" == 1 ]]; then
  $DFC eval "$OUT/pairs.tsv" --methods "$METHODS" --json > "$OUT/eval.jsonl" || true
  grep '"type":"summary"' "$OUT/eval.jsonl"
fi
