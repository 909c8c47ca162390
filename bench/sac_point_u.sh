#!/usr/bin/env bash
# Learning benchmark (not a test): SAC + HER on the point-mass U-maze through the real
# cluster, one run per seed (SEEDS, default "1 2 3"; ENV_STEPS overrides the budget), curves
# as CSV + PNG + summary in docs/results/sac_her_point_u.*
set -euo pipefail
cd "$(dirname "$0")/.."
exec bench/learning_curve.sh deploy/configs/point-u-sac.toml sac_her_point_u "SAC + HER, point U-maze"
