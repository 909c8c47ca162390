#!/usr/bin/env bash
# DisCo RL on Flat World (benchmark, not a test), through the real cluster, the same seeds
# and step budget for each variant; the hard test's score against environment steps on one
# plot, and the table of final scores. Results under docs/results/disco/.
#   subtasks: thesis Figure 5.5 (right). Conditional DisCo, its two relabelling ablations
#     (mean only, covariance only) and HER on the whole task with the oracle dense reward;
#     the score is the multi-step test's objects placed (0..4).
#   single: thesis Figure 5.4's setting with a Gaussian. DisCo with one fitted
#     distribution, HER with the oracle goal, SAC with the oracle reward; the score is
#     whether object 0 ends at the target.
#   one_object: the single task in a world of one object (`flat_world_objects = 1`, the DisCo
#     authors' single-object world), the same three variants.
#   two_objects: the conditional task in a world of two objects, DisCo and HER.
#   two_objects_normalised: the same with the authors' reward normalisation for every
#     variant, and DisCo's two relabelling ablations (thesis Figure 5.5's comparison).
#   subtasks_normalised: conditional DisCo and HER on the four-object world, normalised.
#   SEEDS="1 2 3" ENV_STEPS=100000 bench/disco.sh subtasks
# KEEP=1 keeps seeds already run (see bench/learning_curve.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
task="${1:?usage: bench/disco.sh subtasks|subtasks_normalised|single|one_object|two_objects|two_objects_normalised}"
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-100000}"
case "$task" in
  subtasks) prefix=flat-world; variants="disco disco-mean-only disco-covariance-only her" ;;
  single) prefix=flat-world-single; variants="disco her sac" ;;
  one_object) prefix=flat-world-one-object; variants="disco her sac" ;;
  two_objects) prefix=flat-world-two-object; variants="disco her" ;;
  subtasks_normalised)
    prefix=flat-world; variants="disco-normalised her-normalised"; page=flat_world_normalised ;;
  two_objects_normalised)
    prefix=flat-world-two-object
    variants="disco-normalised disco-mean-only-norm disco-cov-only-norm her-normalised"
    page=flat_world_two_object_normalised ;;
  *) echo "usage: bench/disco.sh subtasks|subtasks_normalised|single|one_object|two_objects|two_objects_normalised" >&2; exit 2 ;;
esac
out=docs/results/disco
page="${page:-${prefix//-/_}}"
mkdir -p "$out"
commit="$(bench/commit_label.sh)"
series=()
for variant in $variants; do
  name="${prefix//-/_}_${variant//-/_}"
  SEEDS="$seeds" ENV_STEPS="$steps" OUT="$out" bench/learning_curve.sh \
    "deploy/configs/${prefix}-${variant}.toml" "$name" "${variant}, Flat World ($task)"
  series+=("${variant}=$out/$name.csv")
done
python3 bench/disco_table.py --task "$task" --out "$out/$page" --commit "$commit" \
  --command "SEEDS=\"$seeds\" ENV_STEPS=$steps bench/disco.sh $task" "${series[@]}"
