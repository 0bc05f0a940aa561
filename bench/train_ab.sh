#!/bin/bash
# `poco train`, one epoch (batch 64, default shards), an older poco binary against the current
# one, interleaved over two rounds on the same data (docs/benchmarks.md, "Training throughput").
#   bench/train_ab.sh OLD_POCO_BINARY [DEMOS.mcap] [POSE_DIR]
# Defaults: the data and pose estimator `poco ablate --config configs/ablations/plug-cpu.toml
# --out reports/plug-cpu` leaves behind. Prints samples/s from each run's summary.json.
set -euo pipefail
old=${1:?usage: bench/train_ab.sh OLD_POCO_BINARY [DEMOS.mcap] [POSE_DIR]}
data=${2:-reports/plug-cpu/data/plug-insert/demos.mcap}
pose=${3:-$(ls -d reports/plug-cpu/data/plug-insert/pose-* | head -1)}
new=target/release/poco
cargo build --release --quiet
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for round in 1 2; do
  for bin in "$old" "$new"; do
    for cfg in dp3 pocodp3; do
      out=$tmp/$round-$cfg-$(basename "$bin")
      extra=()
      [ "$cfg" = pocodp3 ] && extra=(--pose "$pose")
      "$bin" train --config "configs/cpu/$cfg.toml" --data "$data" "${extra[@]}" --out "$out" \
        --epochs 1 --json > /dev/null 2>&1
      python3 -c "import json, sys; d = json.load(open(sys.argv[1])); print(sys.argv[2], d['samples_per_second'])" \
        "$out/summary.json" "round $round $bin $cfg samples/s"
    done
  done
done
