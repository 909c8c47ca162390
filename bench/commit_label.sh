#!/usr/bin/env bash
# The commit a benchmark's results describe: the short hash of HEAD, with "+uncommitted" when
# files other than the results pages (docs/results/) differ from it, new untracked files
# included. Results pages a run or an earlier benchmark leaves behind do not change what the
# code computes.
set -euo pipefail
cd "$(dirname "$0")/.."
changed="$(git status --porcelain -- . ':(exclude)docs/results')"
echo "$(git rev-parse --short HEAD)${changed:++uncommitted}"
