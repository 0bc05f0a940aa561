#!/bin/bash
# Usage: scripts/afl-fuzz.sh [EXECS] [TARGET...]
#
# Coverage-guided fuzzing of poco's binary parsers with AFL++ through afl.rs (stable Rust):
# installs `cargo-afl` (cargo install) and builds its AFL++ (`cargo afl config --build`) when
# they are missing, builds the instrumented harnesses of fuzz/afl, writes seed corpora from
# files poco writes, and runs afl-fuzz on each target for EXECS executions (default 1 000 000).
# Targets: mcap_episodes mcap_pose_sequences safetensors urdf (default: all). Crashing inputs
# are left under runs/afl/TARGET/default/crashes; the summary is printed and written to
# runs/afl/summary.json. See docs/reliability.md, "Coverage-guided fuzzing".
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
EXECS=${1:-1000000}
shift || true
TARGETS=${*:-mcap_episodes mcap_pose_sequences safetensors urdf}
OUT=$ROOT/runs/afl
export PATH="$HOME/.cargo/bin:$PATH"

if ! cargo afl --version >/dev/null 2>&1; then
  echo "installing cargo-afl ..."
  cargo install cargo-afl --locked
fi
# Builds AFL++ and its runtime for this rustc; refuses (harmlessly) when that is done already.
cargo afl config --build >/dev/null 2>&1 || true

cd "$ROOT/fuzz/afl"
echo "building the instrumented harnesses ..."
cargo afl build --release --bins
rm -rf "$OUT/seeds"
mkdir -p "$OUT"
# The seeds are written by an uninstrumented run of the same code (AFL_NO_CFG_FUZZING does not
# matter for it: it only writes files).
./target/release/seeds "$OUT/seeds"

# `-c -`: no CMPLOG instance (afl.rs turns it on by default; here it timed the seeds out).
for t in $TARGETS; do
  echo "fuzzing $t for $EXECS executions ..."
  rm -rf "${OUT:?}/$t"
  AFL_NO_UI=1 AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_AFFINITY=1 \
    cargo afl fuzz -c - -i "$OUT/seeds/$t" -o "$OUT/$t" -E "$EXECS" \
    -- "./target/release/$t" > "$OUT/$t.log" 2>&1 || {
      echo "afl-fuzz failed for $t; its log:"; tail -20 "$OUT/$t.log"; exit 1; }
done

python3 - "$OUT" $TARGETS <<'PY'
import json, os, sys
out, targets = sys.argv[1], sys.argv[2:]
rows = {}
for t in targets:
    stats = {}
    for line in open(os.path.join(out, t, "default", "fuzzer_stats")):
        k, _, v = line.partition(":")
        stats[k.strip()] = v.strip()
    rows[t] = {k: stats.get(k) for k in ["execs_done", "execs_per_sec", "run_time",
               "corpus_count", "bitmap_cvg", "stability", "saved_crashes", "saved_hangs",
               "afl_version"]}
json.dump(rows, open(os.path.join(out, "summary.json"), "w"), indent=2)
print(f"{'target':22} {'execs':>10} {'execs/s':>8} {'corpus':>7} {'coverage':>9} {'crashes':>7} {'hangs':>5}")
for t, r in rows.items():
    print(f"{t:22} {r['execs_done']:>10} {r['execs_per_sec']:>8} {r['corpus_count']:>7} "
          f"{r['bitmap_cvg']:>9} {r['saved_crashes']:>7} {r['saved_hangs']:>5}")
PY
