#!/usr/bin/env bash
# Puts the ONNX Runtime shared library into third_party/onnxruntime/, taken from the official
# `onnxruntime` wheel on PyPI (the only place it is fetched from). dfc finds it there at run time.
# Usage: scripts/fetch_onnxruntime.sh [VERSION]   (default 1.32.0; Linux x86-64, glibc >= 2.28)
set -euo pipefail
version="${1:-1.32.0}"
root="$(cd "$(dirname "$0")/.." && pwd)"
dest="$root/third_party/onnxruntime"
if ls "$dest"/libonnxruntime.so.* >/dev/null 2>&1; then
  echo "ONNX Runtime already in $dest"; exit 0
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download --quiet --no-deps --only-binary=:all: --platform manylinux_2_28_x86_64 \
  --python-version 3.11 --implementation cp -d "$tmp" "onnxruntime==$version"
mkdir -p "$dest"
python3 - "$tmp" "$dest" <<'PY'
import sys, zipfile, pathlib, glob
tmp, dest = sys.argv[1], pathlib.Path(sys.argv[2])
wheel = glob.glob(f"{tmp}/onnxruntime-*.whl")[0]
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        base = name.rsplit("/", 1)[-1]
        if name.startswith("onnxruntime/capi/") and base.startswith("libonnxruntime"):
            (dest / base).write_bytes(z.read(name))
            print("extracted", base)
PY
echo "ONNX Runtime $version in $dest"
