#!/bin/bash
# Same-run rounds: whole-policy batch-1 latency and the training step, poco beside PyTorch
# (docs/benchmarks.md, "Whole policies" and "Training throughput", sixth round). Usage:
# [ROUNDS="1 2"] [OUT=dir] [PY=python-with-torch] bash bench/round_policy_train.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-bench/results-20261221-s15}
mkdir -p "$OUT"
PY=${PY:-bench/.venv/bin/python}
cargo build --release -q -p poco-cli
for rep in ${ROUNDS:-1 2}; do
  echo "== round $rep $(date -u +%H:%M:%S)"
  ./target/release/poco bench --config configs/cpu/pocodp3.toml --config configs/cpu/fm.toml \
    --config configs/cpu/wo-ref.toml --config configs/cpu/dp3.toml --repeat 50 --json > $OUT/policy_round$rep.json
  ./target/release/poco bench --config configs/cpu/pocodp3.toml --config configs/cpu/fm.toml \
    --config configs/cpu/wo-ref.toml --config configs/cpu/dp3.toml --repeat 50 2>&1 | grep "^|" | tee $OUT/policy_round$rep.md
  for c in pocodp3 fm wo-ref dp3; do
    $PY bench/torch_policy.py --config configs/cpu/$c.toml --threads 2 --repeat 50 2>&1 | tail -1
  done | tee $OUT/torch_policy_round$rep.txt
  ROUNDS=$rep OUT=$OUT PY=$PY bash bench/round_train.sh | grep -v "^== "
done
echo "== done $(date -u +%H:%M:%S)"
