#!/usr/bin/env bash
# Skew-Fit with a real policy (a benchmark, not a test): SAC + HER on the point U-maze from a
# fixed start, exploring toward Skew-Fit goals (alpha = -1 with decoder std 0.15 and 0.3,
# alpha = -1 with goals sampled from the VAE, alpha = -0.5) vs the unskewed control (alpha = 0),
# through the real cluster, SEEDS seeds each (default "1 2 3"; ENV_STEPS overrides the budget).
# Learning curves of each condition via bench/learning_curve.sh, then coverage + success side
# by side in docs/results/skewfit_point_u.{csv,png,md}. KEEP=1 reuses finished runs.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${SEEDS:-1 2 3}"
out="${OUT:-docs/results}"
commit="$(bench/commit_label.sh)"
bench/learning_curve.sh deploy/configs/point-u-skewfit.toml skewfit_point_u_alpha_m1 "SAC + HER + Skew-Fit (alpha = -1), point U-maze, fixed start"
bench/learning_curve.sh deploy/configs/point-u-skewfit-smooth.toml skewfit_point_u_alpha_m1_smooth "SAC + HER + Skew-Fit (alpha = -1, decoder std 0.3), point U-maze, fixed start"
bench/learning_curve.sh deploy/configs/point-u-skewfit-vae.toml skewfit_point_u_vae "SAC + HER + Skew-Fit (alpha = -1, goals sampled from the VAE), point U-maze, fixed start"
bench/learning_curve.sh deploy/configs/point-u-skewfit-alpha-half.toml skewfit_point_u_alpha_half "SAC + HER + Skew-Fit (alpha = -0.5), point U-maze, fixed start"
bench/learning_curve.sh deploy/configs/point-u-skewfit-alpha0.toml skewfit_point_u_alpha_0 "SAC + HER, unskewed goals (alpha = 0), point U-maze, fixed start"
skewed=() smooth=() vae=() half=() plain=()
for seed in $seeds; do
  skewed+=("bench-runs/skewfit-point-u-alpha-m1-seed$seed")
  smooth+=("bench-runs/skewfit-point-u-alpha-m1-smooth-seed$seed")
  vae+=("bench-runs/skewfit-point-u-vae-seed$seed")
  half+=("bench-runs/skewfit-point-u-alpha-half-seed$seed")
  plain+=("bench-runs/skewfit-point-u-alpha-0-seed$seed")
done
python3 bench/plot_skewfit_point.py --out "$out" --name skewfit_point_u --commit "$commit" \
  --machine "$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" \
  --command "SEEDS=\"$seeds\"${ENV_STEPS:+ ENV_STEPS=$ENV_STEPS} bench/skewfit_point.sh" \
  --condition "alpha = -1" "${skewed[@]}" --condition "alpha = -1, decoder std 0.3" "${smooth[@]}" \
  --condition "alpha = -1, goals from the VAE" "${vae[@]}" \
  --condition "alpha = -0.5" "${half[@]}" --condition "alpha = 0" "${plain[@]}" > "$out/skewfit_point_u.md"
cat "$out/skewfit_point_u.md"
