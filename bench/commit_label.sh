#!/usr/bin/env bash
# The commit a benchmark's results describe: the short hash of HEAD, with "+uncommitted" when
# tracked files other than the results pages (docs/results/) differ from it. Results pages a
# run or an earlier benchmark leaves behind do not change what the code computes.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':(exclude)docs/results' || echo '+uncommitted')"
