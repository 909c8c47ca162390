#!/usr/bin/env bash
# The RIS learner update against PyTorch (bench/torch_ris_update.py), side by side in one command:
#   bench/ris_vs_torch.sh [ROUNDS]     (default 5 rounds, about 9 minutes; an idle machine helps:
#                                        single rounds swing with the host's load, see the results)
#   CONFIGS=256x1 bench/ris_vs_torch.sh 20   (only batch 256 at one thread, 20 rounds)
#   BACKENDS=gemm,mkl bench/ris_vs_torch.sh  (the Rust side twice a round: products on the
#                                        gemm crate and on Intel MKL, fetched by
#                                        deploy/install-mkl.sh unless GCRL_MKL_LIB is set)
#   ISA=avx2 bench/ris_vs_torch.sh       (both sides on their AVX2 paths on an AVX-512 CPU: the
#                                        Rust update built without nets' `avx512` feature,
#                                        PyTorch and its MKL capped at AVX2 by their own switches)
# Installs torch (and matplotlib) from PyPI if missing, builds the update benchmark, and writes
# docs/results/ris_vs_torch.{csv,md,png} and ris_vs_torch_rounds.csv (OUT_PREFIX overrides).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -c "import torch" 2>/dev/null || python3 -m pip install --quiet torch
python3 -c "import matplotlib" 2>/dev/null || python3 -m pip install --quiet matplotlib
features=()
case "${ISA:-native}" in
  native) ;;
  avx2)
    # A separate target folder: the default build's artefacts stay as they are.
    features=(--no-default-features)
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}/avx2"
    export ATEN_CPU_CAPABILITY=avx2 MKL_ENABLE_INSTRUCTIONS=AVX2 ;;
  *) echo "ris_vs_torch: ISA=$ISA: expected native or avx2" >&2; exit 2 ;;
esac
bin=$(cargo bench -p learner --bench update "${features[@]}" --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "update" and m.get("executable"):
        print(m["executable"])')
if [[ ",${BACKENDS:-gemm}," == *,mkl,* ]]; then
  GCRL_MKL_LIB="${GCRL_MKL_LIB:-$(deploy/install-mkl.sh)}"; export GCRL_MKL_LIB
  # The MKL products against nalgebra's before any timing.
  cargo test --release --quiet -p nets --test mkl -- --ignored >/dev/null \
    || { echo "ris_vs_torch: MKL's products are wrong (cargo test -p nets --test mkl -- --ignored)" >&2; exit 1; }
fi
anchor="${ANCHOR:-bench/torch_ris_update.py}"
python3 bench/ris_vs_torch.py "$bin" "$anchor" "${OUT_PREFIX:-docs/results/ris_vs_torch}" "${1:-5}"
