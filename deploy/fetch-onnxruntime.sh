#!/usr/bin/env bash
# Fetch ONNX Runtime's shared library for smagrip's `--inference onnxruntime`.
#
# The library ships inside PyPI's `onnxruntime` wheel (onnxruntime/capi/libonnxruntime.so.*);
# this downloads that wheel with pip (no other registry is needed) and extracts only the
# library. Prints the library's path on stdout; point smagrip at it with
#   SMAGRIP_ONNXRUNTIME_LIB=$(deploy/fetch-onnxruntime.sh) smagrip eval --controller dqn
#
# Usage: deploy/fetch-onnxruntime.sh [DEST_DIR]   (default: target/onnxruntime)
# ONNXRUNTIME_VERSION overrides the version (must be >= 1.24, ort's API level).
set -euo pipefail
version="${ONNXRUNTIME_VERSION:-1.24.4}"
dest="${1:-target/onnxruntime}"
lib="$dest/libonnxruntime.so.$version"
if [ -f "$lib" ]; then
  echo "$lib"
  exit 0
fi
mkdir -p "$dest"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
  --dest "$tmp" "onnxruntime==$version" >&2
python3 - "$tmp" "$dest" "$version" <<'PY'
import glob, os, sys, zipfile
wheel_dir, dest, version = sys.argv[1:4]
wheels = glob.glob(os.path.join(wheel_dir, "onnxruntime-*.whl"))
if not wheels:
    sys.exit("no onnxruntime wheel was downloaded")
with zipfile.ZipFile(wheels[0]) as z:
    name = f"onnxruntime/capi/libonnxruntime.so.{version}"
    if name not in z.namelist():
        found = [n for n in z.namelist() if "libonnxruntime.so" in n]
        sys.exit(f"{name} not in {wheels[0]} (found {found})")
    with z.open(name) as src, open(os.path.join(dest, os.path.basename(name)), "wb") as out:
        out.write(src.read())
PY
echo "$lib"
