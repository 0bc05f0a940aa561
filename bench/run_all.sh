#!/usr/bin/env bash
# Every benchmark of docs/benchmarks.md, one after the other, with the PyTorch / numpy references
# in the same run. Needs a Python with torch and numpy for the references:
#   python3 -m venv bench/.venv && bench/.venv/bin/pip install torch numpy
# Run on a quiet machine from the repository root:
#   bench/run_all.sh [OUT_DIR]        (default reports/bench-<date>)
# Each part's raw output lands in OUT_DIR/<part>.txt; docs/benchmarks.md quotes them.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-reports/bench-$(date -u +%Y%m%d-%H%M)}
PYTHON=${PYTHON:-bench/.venv/bin/python}
mkdir -p "$OUT"
export CARGO_TERM_COLOR=never
run() { local name=$1; shift; echo "== $name: $*" | tee "$OUT/$name.txt"; "$@" >>"$OUT/$name.txt" 2>&1 || echo "FAILED ($?)" >>"$OUT/$name.txt"; tail -3 "$OUT/$name.txt"; }
cargo build --release --workspace --all-targets -q
lscpu | grep -E "Model name|^CPU\(s\)|Flags" | sed 's/Flags:.*\(avx512f\).*/Flags: ... avx512f .../' >"$OUT/machine.txt"
# poco-tensor against PyTorch (2 threads) and numpy/OpenBLAS GEMM.
run tensor cargo bench -p poco-tensor --bench tensor -- --quick
run tensor-torch "$PYTHON" bench/torch_tensor.py
run tensor-numpy env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "$PYTHON" bench/torch_tensor.py --numpy-gemm
# GEMM through Tensor::matmul beside numpy/OpenBLAS on two threads (the summary's GEMM row).
run gemm-probe cargo run --release -q -p poco-tensor --example gemm_probe -- 10
run gemm-numpy-t2 env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=2 \
  "$PYTHON" bench/torch_tensor.py --numpy-gemm --reps 10
# The ResNet-18 trunk in training (docs/benchmarks.md "conv2d: direct kernels"): poco, poco on
# im2col only, PyTorch, at the tactile trunk of w/o PoseEst and the pose estimator's, 1 and 2 threads.
for args in "256 64 16 5" "32 84 64 5"; do
  for t in 1 2; do
    tag="resnet-${args// /-}-t$t"
    run "$tag" env RAYON_NUM_THREADS=$t cargo run --release -q -p poco-tensor --example resnet_probe -- $args
    run "$tag-im2col" env POCO_CONV2D_IM2COL=1 RAYON_NUM_THREADS=$t \
      cargo run --release -q -p poco-tensor --example resnet_probe -- $args
    run "$tag-torch" "$PYTHON" bench/torch_resnet_probe.py $args --threads $t
  done
done
# poco-diffusion U-Net against PyTorch eager.
PYTHON=$PYTHON run unet bash bench/unet_compare.sh
run steps-sweep cargo run --release -q -p poco-diffusion --example steps_sweep
# Encoders.
run pointcloud cargo bench -p poco-pointcloud -- --quick
run tactile cargo bench -p poco-tactile -- --quick
run fusion cargo bench -p poco-fusion -- --quick
run encoders-torch "$PYTHON" bench/torch_encoders.py time --threads 2 --repeat 30 --warmup 3
# Robot, simulator, data.
run robot cargo bench -p poco-robot --bench ik -- --quick
run sim env RAYON_NUM_THREADS=1 cargo run --release -q -p poco-sim --example step_rate
run data cargo bench -p poco-data --bench episode_io -- --quick
# Whole policies.
run policy cargo run --release -q -- bench --dir configs/cpu
# Whole policies and the training step beside PyTorch, three rounds in one run (its own
# raw files under $OUT/round).
run policy-train-rounds env ROUNDS="1 2 3" OUT="$OUT/round" PY="$PYTHON" bash bench/round_policy_train.sh
# One training step at batch 64 (docs/benchmarks.md, "Training throughput"): poco with 1 and 2
# shards, then PyTorch eager, on 1 and 2 threads.
for t in 1 2; do
  run "train-step-t$t" env RAYON_NUM_THREADS=$t cargo bench -p poco-eval --bench train_step -- nomatch
  run "train-step-torch-t$t" "$PYTHON" bench/torch_train_step.py --config configs/cpu/pocodp3.toml \
    --config configs/cpu/dp3.toml --config configs/cpu/wo-poseest.toml --threads $t
done
# The training step again as short alternating poco / PyTorch runs per config (steadier when
# the machine's speed drifts; seventh round).
for c in pocodp3 dp3 wo-poseest; do
  run "train-interleave-$c" env N=6 CONFIG=$c PY="$PYTHON" bash bench/interleave_train.sh
done
# The ResNet-18 trunk's non-convolution ops beside PyTorch.
run norm-probe env RAYON_NUM_THREADS=1 cargo run --release -q -p poco-tensor --example norm_probe
run norm-probe-torch "$PYTHON" bench/torch_norm_probe.py --threads 1
# Issue 16's conv2d trunk measurement, alternating poco / PyTorch (session 17; its raw files
# and trunk_summary.jsonl under $OUT/trunk).
run trunk-rounds env N=3 OUT="$OUT/trunk" PY="$PYTHON" bash bench/trunk_rounds.sh
# The DP3 encoder's per-point layers at training batch sizes beside PyTorch (session 17).
for t in 1 2; do
  run "per-point-t$t" env RAYON_NUM_THREADS=$t cargo run --release -q -p poco-tensor --example per_point_probe -- 10 $((64 * t))
  run "per-point-torch-t$t" "$PYTHON" bench/torch_per_point_probe.py 10 $((64 * t)) --threads $t
done
# Whole policies with bfloat16 U-Net weights (session 17).
run policy-bf16 cargo run --release -q -- bench --config configs/cpu/pocodp3.toml \
  --config configs/cpu/dp3.toml --repeat 50 --unet-weights bf16
# The machine's memory read bandwidth (the batch-1 U-Net's roofline), then the paper-sized
# PoCoDP3 with f32 and bfloat16 U-Net weights beside PyTorch (session 18).
run read-bandwidth cargo run --release -q -p poco-tensor --example read_bandwidth
run policy-paper cargo run --release -q -- bench --config configs/paper/pocodp3.toml --repeat 10
run policy-paper-bf16 cargo run --release -q -- bench --config configs/paper/pocodp3.toml \
  --repeat 10 --unet-weights bf16
run policy-paper-torch "$PYTHON" bench/torch_policy.py --config configs/paper/pocodp3.toml \
  --threads 2 --repeat 10
echo "all parts in $OUT"
