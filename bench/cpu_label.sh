#!/usr/bin/env bash
# The CPU a benchmark ran on, for its results page: the model name, the family and model
# numbers (one model name such as "AMD EPYC" covers Zen 1 to Zen 5, whose vector units
# differ), and the widest vector extension the kernels can use, e.g.
#   AMD EPYC (CPU family 25, model 1; AVX2 + FMA, no AVX-512)
set -euo pipefail
field() { sed -n "s/^$1[[:space:]]*: *//p" /proc/cpuinfo | head -1; }
flags=" $(field flags) "
if [[ "$flags" == *" avx512f "* ]]; then
  isa="AVX-512"
elif [[ "$flags" == *" avx2 "* && "$flags" == *" fma "* ]]; then
  isa="AVX2 + FMA, no AVX-512"
elif [[ "$flags" == *" avx2 "* ]]; then
  isa="AVX2, no FMA"
else
  isa="neither AVX2 nor AVX-512"
fi
echo "$(field 'model name') (CPU family $(field 'cpu family'), model $(field model); $isa)"
