#!/usr/bin/env bash
# The ablation table of models/README.md: one `dfc eval` per variant on the same correspondences
# (the same manifests, the same FPFH), printing recall / mean RE / mean TE / median time per
# manifest. Variants: the shipped configuration, eigenvector weights, N_S 100 and 500, no ICP
# (DFC-v1), spatial NMS of the seeds, the network's seeds with the learning-free solver's spatial
# local sets (what the features add), and the other trained embeddings (ONNX files given).
#
#   models/train/scripts/ablation.sh OUT [NAME=OTHER.onnx ...] -- MANIFEST...
#
# The shipped variants use the shipped models (indoor or outdoor by tau); NAME=OTHER.onnx runs
# that model on every pair (an indoor-trained alternative embedding, on KITTI too).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
OUT=$1; shift
OTHERS=()
while [[ "$1" != "--" ]]; do OTHERS+=("$1"); shift; done
shift
mkdir -p "$OUT"; OUT=$(realpath "$OUT")
DFC="$ROOT/target/release/dfc"
printf '[model]\nweighting = "eigenvector"\n' > "$OUT/eigenvector.toml"
printf '[solver]\nnum_seeds = 100\n' > "$OUT/seeds100.toml"
printf '[solver]\nnum_seeds = 500\n' > "$OUT/seeds500.toml"
printf '[model]\nseed_nms_radius_tau = 1.0\n' > "$OUT/seed_nms.toml"
printf '[model]\nlocal_sets = "spatial"\nseed_nms_radius_tau = 1.0\n' > "$OUT/spatial.toml"
run() { # name, then dfc eval flags
  local name=$1; shift
  for m in "${MANIFESTS[@]}"; do
    local set; set=$(basename "$(dirname "$m")")
    "$DFC" eval "$m" --methods dfc --json "$@" > "$OUT/$name.$set.jsonl" || true
    grep '"type":"summary"' "$OUT/$name.$set.jsonl" | grep '"dataset":"all"' \
      | sed "s/^/$name $set /"
  done
}
MANIFESTS=("$@")
run shipped
run eigenvector --config "$OUT/eigenvector.toml"
run seeds100 --config "$OUT/seeds100.toml"
run seeds500 --config "$OUT/seeds500.toml"
run no_icp --no-refine
run seed_nms --config "$OUT/seed_nms.toml"
run spatial_local_sets --config "$OUT/spatial.toml"
for o in "${OTHERS[@]}"; do run "${o%%=*}" --model "$(realpath "${o#*=}")"; done
