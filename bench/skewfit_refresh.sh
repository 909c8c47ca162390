#!/usr/bin/env bash
# Skew-Fit's full density refresh on one and on two threads (benchmark, not a test): the
# time at 1e5 and 1e6 stored states, FLOP rate, the fraction of the same cores' GEMM rate
# at the refresh's dominant product (measured in the same process), and one chunk's time
# (the longest the replay server's loop waits). Writes docs/results/skewfit_refresh_threads.md
# (OUT names another directory, NAME another page).
#   bench/skewfit_refresh.sh
#   NAME=skewfit_refresh_threads_zen5 bench/skewfit_refresh.sh
#   ISA=avx2 NAME=... bench/skewfit_refresh.sh   (on an AVX-512 CPU: the products on their
#                                                AVX2 paths, nets without its `avx512` feature)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-docs/results}/${NAME:-skewfit_refresh_threads}.md"
commit="$(bench/commit_label.sh)"
cpu="$(bench/cpu_label.sh)"
case "${ISA:-native}" in
  native) features=(); isa="" ;;
  avx2)
    # A separate target folder: the default build's artefacts stay as they are.
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}/avx2"
    features=(--no-default-features); isa=", the products on their AVX2 paths" ;;
  *) echo "skewfit_refresh: ISA=$ISA: expected native or avx2" >&2; exit 2 ;;
esac
cargo bench -p replay-server "${features[@]}" --bench refresh --no-run --quiet 2>/dev/null
results=$(for cfg in "1 256" "2 256" "2 512"; do
  set -- $cfg
  echo "== skew_fit.refresh_threads = $1, refresh_chunk = $2"
  cargo bench -p replay-server "${features[@]}" --bench refresh --quiet -- --threads "$1" --chunk "$2"
done)
echo "$results"
cat > "$out" <<MD
# Skew-Fit: a full density refresh on one and two threads

Commit $commit, $cpu$isa, $(nproc) cores, nothing else running; command
\`${ISA:+ISA=$ISA }bench/skewfit_refresh.sh\` (\`cargo bench -p replay-server --bench refresh\` per setting).
Model: the default \`[skew_fit]\` (thesis sizes: encoder and decoder [400, 300], latent 8),
N = 10 importance samples per state, 2-D states. "fraction_of_gemm" is the refresh's FLOP
rate over the rate of the same number of cores at the decoder's dominant product (300 x 400
by 400 x chunk N): that many single-threaded products side by side, in the same process,
the best of 5 rounds run before and 5 after each refresh (so a reference taken in a slow
phase of a shared host does not make the fraction read high). "one chunk" is the longest a
refresh makes the replay server's loop wait.

\`\`\`
$results
\`\`\`

\`skew_fit.refresh_threads\` (default 1) splits each chunk's columns over that many threads
with the same kernels and no extra copies. On a 2-core machine whose learner holds both
cores (\`learner.threads = "auto"\`), a second team spinning beside the learner's would slow
both, so the default stays 1. Set it where the learner leaves cores free.
MD
echo "wrote $out"
