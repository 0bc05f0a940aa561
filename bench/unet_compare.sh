#!/usr/bin/env bash
# U-Net forward time, poco's packed inference path against PyTorch eager, same configuration
# (Da 10, condition 256, step embedding 128, kernel 5, H 16) and thread counts, one after the
# other on the same machine. Needs a Python with torch and numpy (python3 -m venv venv &&
# venv/bin/pip install torch numpy); set PYTHON to it (default bench/.venv/bin/python).
#
#   bench/unet_compare.sh            # from the repository root
#
# At batch 1 poco also runs with bfloat16 weights (`--weights bf16`), printing that path's
# largest output difference from the f32 weights.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-bench/.venv/bin/python}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}
cargo build -q -p poco-diffusion --release --example unet_latency
POCO="$CARGO_TARGET_DIR/release/examples/unet_latency"
for dims in 128,256,512 512,1024,2048; do
  for threads in 1 2; do
    for batch in 1 64; do
      if [ "$dims" = 512,1024,2048 ] && [ "$batch" = 64 ] && [ "$threads" = 1 ]; then continue; fi
      repeat=$([ "$batch" = 1 ] && echo 30 || echo 4)
      "$POCO" --down-dims "$dims" --batch "$batch" --threads "$threads" --repeat "$repeat"
      # Batch 1 also with bfloat16 weights (PackedUnet::with_bf16_weights; batches keep f32).
      if [ "$batch" = 1 ]; then
        "$POCO" --down-dims "$dims" --batch 1 --threads "$threads" --repeat "$repeat" --weights bf16
      fi
      "$PYTHON" bench/torch_unet.py time --down-dims "$dims" --batch "$batch" --threads "$threads" \
        --repeat "$([ "$batch" = 1 ] && echo 30 || echo 4)" | tail -1
    done
  done
done
