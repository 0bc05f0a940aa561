#!/usr/bin/env bash
# Copies what `poco eval --run` needs of a trained run into models/NAME (config, run.json,
# summary, metrics, loss curve, the pose estimator copy, and the chosen checkpoint with its EMA
# weights and normaliser — no optimiser state, no live weights), plus the run's evaluation
# reports. Usage: scripts/ship_model.sh RUN_DIR NAME [CHECKPOINT]
set -euo pipefail
run=${1:?usage: ship_model.sh RUN_DIR NAME [CHECKPOINT]}
name=${2:?usage: ship_model.sh RUN_DIR NAME [CHECKPOINT]}
root=$(cd "$(dirname "$0")/.." && pwd)
ckpt=${3:-$(cat "$run/checkpoints/latest")}
[ -d "$run/checkpoints/$ckpt" ] || { echo "error: $run has no checkpoint $ckpt" >&2; exit 1; }
dest="$root/models/$name"
tmp="$root/models/.$name.tmp-$$"
rm -rf "$tmp"; mkdir -p "$tmp/checkpoints/$ckpt"
for f in config.toml run.json summary.json metrics.jsonl loss.png; do
  [ -f "$run/$f" ] && cp "$run/$f" "$tmp/"
done
[ -d "$run/pose" ] && cp -r "$run/pose" "$tmp/pose"
for f in ema.safetensors normalizer.safetensors state.json; do
  cp "$run/checkpoints/$ckpt/$f" "$tmp/checkpoints/$ckpt/"
done
# Checksums (runs since 2026-12-20) cover the shipped files; the ones left out are skipped.
if [ -f "$run/checkpoints/$ckpt/checksums.json" ]; then
  cp "$run/checkpoints/$ckpt/checksums.json" "$tmp/checkpoints/$ckpt/"
fi
printf '%s' "$ckpt" > "$tmp/checkpoints/latest"
if [ -d "$run/eval" ]; then mkdir -p "$tmp/eval"; cp "$run"/eval/"$ckpt"_* "$tmp/eval/" 2>/dev/null || true; fi
rm -rf "$dest"; mv "$tmp" "$dest"
du -sh "$dest"
