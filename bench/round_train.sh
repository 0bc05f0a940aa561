#!/bin/bash
# Same-run rounds of the training step only, poco beside PyTorch (docs/benchmarks.md,
# "Training throughput", seventh round). Usage:
# [ROUNDS="1 2 3"] [OUT=dir] [PY=python-with-torch] bash bench/round_train.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-bench/results-20261221-s16}
mkdir -p "$OUT"
PY=${PY:-bench/.venv/bin/python}
cargo bench -p poco-eval --bench train_step --no-run -q 2>/dev/null
for rep in ${ROUNDS:-1 2 3}; do
  echo "== round $rep $(date -u +%H:%M:%S)"
  POCO_BENCH_CONFIGS=pocodp3.toml,dp3.toml,wo-poseest.toml cargo bench -q -p poco-eval --bench train_step -- nomatch 2>&1 \
    | grep -E "per step|shard|assembly" | tee $OUT/train_step_round$rep.txt
  $PY bench/torch_train_step.py --config configs/cpu/pocodp3.toml --config configs/cpu/dp3.toml \
    --config configs/cpu/wo-poseest.toml --threads 2 2>&1 | grep torch | tee $OUT/torch_train_step_round$rep.txt
done
echo "== done $(date -u +%H:%M:%S)"
