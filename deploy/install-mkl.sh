#!/usr/bin/env bash
# Fetches Intel MKL (the `mkl` wheel from PyPI, Intel Simplified Software License) into a
# cache folder and prints the path of its runtime library, for the learner's optional MKL
# backend (nets/src/linalg.rs):
#   export GCRL_MKL_LIB=$(deploy/install-mkl.sh)
# Only the libraries that single-precision GEMM in MKL's sequential layer loads are kept
# (~280 MB of the ~550 MB unpacked wheel). Idempotent; MKL_DIR overrides the folder
# (default ~/.cache/gcrl-mkl/VERSION).
set -euo pipefail
version="${MKL_VERSION:-2025.3.1}"
dir="${MKL_DIR:-$HOME/.cache/gcrl-mkl/$version}"
libs=(libmkl_rt libmkl_core libmkl_sequential libmkl_intel_lp64 libmkl_avx512 libmkl_avx2 libmkl_def)
if [ ! -e "$dir/libmkl_rt.so.2" ]; then
  tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
  echo "install-mkl: downloading mkl==$version from PyPI (~200 MB)" >&2
  python3 -m pip download --quiet --no-deps --only-binary=:all: "mkl==$version" -d "$tmp" >&2
  # Extract the kept libraries only, into a side folder moved in place when complete.
  mkdir -p "$(dirname "$dir")"; rm -rf "$dir.partial"; mkdir "$dir.partial"
  python3 - "$tmp"/mkl-*.whl "$dir.partial" "${libs[@]}" <<'PY'
import os, shutil, sys, zipfile
wheel, out, *libs = sys.argv[1:]
with zipfile.ZipFile(wheel) as z:
    names = z.namelist()
    for lib in libs:
        member = [n for n in names if n.endswith(f"/lib/{lib}.so.2")]
        if not member:
            sys.exit(f"install-mkl: {wheel} has no {lib}.so.2")
        with z.open(member[0]) as src, open(os.path.join(out, lib + ".so.2"), "wb") as dst:
            shutil.copyfileobj(src, dst)
PY
  mv "$dir.partial" "$dir"
  echo "install-mkl: installed in $dir" >&2
fi
echo "$dir/libmkl_rt.so.2"
