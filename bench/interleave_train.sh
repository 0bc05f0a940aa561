#!/bin/bash
# Short alternating runs of one config's training step, poco (`poco train`'s two-shard step)
# then PyTorch eager (2 threads), N times: on a machine whose speed drifts within minutes the
# ratio of the two medians is steadier than one long run of each (docs/benchmarks.md, seventh
# round). Usage: [N=8] [STEPS=8] [CONFIG=wo-poseest] [PY=python-with-torch] bash bench/interleave_train.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-bench/.venv/bin/python}
N=${N:-8}
CONFIG=${CONFIG:-wo-poseest}
cargo bench -p poco-eval --bench train_step --no-run -q 2>/dev/null
BIN=$(ls -t target/release/deps/train_step-* | grep -v '\.d$' | head -1)
for i in $(seq 1 "$N"); do
  p=$(cd crates/eval && POCO_BENCH_SHARDED_ONLY=${STEPS:-8} POCO_BENCH_CONFIGS=$CONFIG.toml "../../$BIN" --bench 2>&1 \
    | grep "shard(s):" | sed -E 's/.*shard\(s\): ([0-9.]+) ms.*/\1/')
  t=$($PY bench/torch_train_step.py --config configs/cpu/$CONFIG.toml --threads 2 --warmup 1 --repeat ${STEPS:-8} 2>&1 \
    | grep torch | sed -E 's/.*: ([0-9.]+) ms per step median.*/\1/')
  echo "$i $(date -u +%H:%M:%S) poco $p torch $t"
done | tee "${LOG:-/dev/null}" | python3 -c "
import statistics, sys
rows = [l.split() for l in sys.stdin if l.strip()]
for r in rows:
    print(' '.join(r))
p = statistics.median(float(r[3]) for r in rows)
t = statistics.median(float(r[5]) for r in rows)
print(f'$CONFIG: median poco {p:.1f} ms, PyTorch {t:.1f} ms, PyTorch / poco {t / p:.2f}x over {len(rows)} alternations')
"
