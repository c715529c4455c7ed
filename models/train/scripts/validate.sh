#!/usr/bin/env bash
# Validation of a training checkpoint on data it never saw: exports it to ONNX (the knn_index
# variant, as shipped) and runs `dfc eval --methods dfc,geometric` on manifests, writing
# OUT/NAME.jsonl per manifest and printing the summaries.
#
#   models/train/scripts/validate.sh CHECKPOINT OUT MANIFEST... [-- extra dfc eval flags]
#
# Manifests: the fixed synthetic benchmark (benchmarks/make_synthetic.sh, seeds 1-4; the
# training sets use other seeds) and ../shared/data/real/pairs.tsv.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
CK=$(realpath "$1"); OUT=$2; shift 2
MANIFESTS=()
while [[ $# -gt 0 && "$1" != "--" ]]; do MANIFESTS+=("$(realpath "$1")"); shift; done
[[ "${1:-}" == "--" ]] && shift
mkdir -p "$OUT"; OUT=$(realpath "$OUT")
cd "$ROOT/models/train"
PYTHONPATH=. "$ROOT/.venv-train/bin/python" -m dfc_train.export --checkpoint "$CK" --onnx "$OUT/model.onnx" --knn-input 2>/dev/null
cd "$ROOT"
for m in "${MANIFESTS[@]}"; do
  name=$(basename "$(dirname "$m")")
  target/release/dfc eval "$m" --methods "${METHODS:-dfc,geometric}" --model "$OUT/model.onnx" --json "$@" > "$OUT/$name.jsonl" || true
  echo "== $name"; grep '"type":"summary"' "$OUT/$name.jsonl" | grep '"dataset":"all"' || true
done
