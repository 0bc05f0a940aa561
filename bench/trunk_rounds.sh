#!/bin/bash
# Issue 16's conv2d measurement: one training pass (forward + backward) of the ResNet-18 trunk,
# poco (crates/tensor/examples/resnet_probe.rs) then PyTorch eager (bench/torch_resnet_probe.py),
# alternated N times for each shape and thread count (the machine's speed drifts within
# minutes; docs/benchmarks.md). Prints the best pass of each side and their ratio. Each run
# keeps its raw output and its trunk_summary.jsonl in a folder of its own, $OUT/run-<UTC time>
# (an earlier run's files are never overwritten), and appends its summary lines, tagged with
# the run, to $OUT/trunk_summary_all.jsonl.
# Usage: [N=3] [OUT=dir] [PY=python-with-torch] [SHAPES="256 32 16 5;..."] bash bench/trunk_rounds.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-bench/.venv/bin/python}
N=${N:-3}
ROOT=${OUT:-bench/results-trunk}
RUN=$(date -u +%Y%m%d-%H%M%S)
OUT="$ROOT/run-$RUN"
SHAPES=${SHAPES:-"256 32 16 5;256 64 16 5;32 84 64 5"}
mkdir -p "$OUT"
: > "$OUT/trunk_summary.jsonl"
cargo build --release -q -p poco-tensor --example resnet_probe
BIN=target/release/examples/resnet_probe
IFS=';' read -ra shapes <<< "$SHAPES"
for args in "${shapes[@]}"; do
  for t in 1 2; do
    tag="trunk-${args// /-}-t$t"
    : > "$OUT/$tag.txt"
    : > "$OUT/$tag-torch.txt"
    for i in $(seq 1 "$N"); do
      echo "  $(date -u +%H:%M:%S) $tag alternation $i/$N" >&2
      RAYON_NUM_THREADS=$t "$BIN" $args >> "$OUT/$tag.txt"
      "$PY" bench/torch_resnet_probe.py $args --threads "$t" >> "$OUT/$tag-torch.txt"
    done
    python3 - "$OUT/$tag.txt" "$OUT/$tag-torch.txt" "$args" "$t" "$OUT/trunk_summary.jsonl" <<'PY'
import json, re, sys
def best(path):
    v = [float(m[1]) for m in re.finditer(r"forward \+ backward best ([0-9.]+) ms", open(path).read())]
    return min(v), len(v)
(p, n), (t, _) = best(sys.argv[1]), best(sys.argv[2])
b, size, width, _ = map(int, sys.argv[3].split())
threads = int(sys.argv[4])
print(f"ResNet-18 width {width} at {size} px, batch {b}, {threads} thread(s): best pass "
      f"poco {p:.1f} ms, PyTorch {t:.1f} ms, PyTorch / poco {t / p:.2f}x over {n} alternations")
with open(sys.argv[5], "a") as f:
    f.write(json.dumps({"width": width, "size": size, "batch": b, "threads": threads,
                        "poco_best_ms": p, "torch_best_ms": t, "ratio": t / p, "alternations": n}) + "\n")
PY
  done
done | tee "$OUT/trunk_summary.txt"
python3 - "$OUT/trunk_summary.jsonl" "$ROOT/trunk_summary_all.jsonl" "$RUN" <<'PY'
import json, sys
with open(sys.argv[2], "a") as out:
    for line in open(sys.argv[1]):
        row = json.loads(line)
        row["run"] = sys.argv[3]
        out.write(json.dumps(row) + "\n")
PY
echo "raw output and summary in $OUT" >&2
