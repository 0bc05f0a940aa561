#!/usr/bin/env python3
"""PyTorch eager reference for crates/tensor/examples/per_point_probe.rs: the DP3 point-cloud
encoder's per-point layers at a training batch (CLOUDS clouds of 256 points, Linear → LayerNorm
→ ReLU for widths 3 → 32 → 64 → 128, then the max over points), forward and forward + backward
of the sum of the pooled features, best of REPS. Usage:
torch_per_point_probe.py [REPS] [CLOUDS] --threads N"""

import argparse
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("args", nargs="*", type=int)
p.add_argument("--threads", type=int, default=2)
a = p.parse_args()
reps, clouds = (a.args + [20, 64][len(a.args):])[:2]
points, widths = 256, [3, 32, 64, 128]
torch.set_num_threads(a.threads)
torch.manual_seed(1)
layers = torch.nn.Sequential(
    *[m for i, o in zip(widths, widths[1:]) for m in (torch.nn.Linear(i, o), torch.nn.LayerNorm(o), torch.nn.ReLU())]
)
x = torch.randn(clouds, points, 3)
fwd, allt = float("inf"), float("inf")
for _ in range(reps + 2):
    t = time.perf_counter()
    pooled = layers(x).amax(dim=1)
    f = time.perf_counter() - t
    pooled.sum().backward()
    layers.zero_grad(set_to_none=True)
    fwd, allt = min(fwd, f), min(allt, time.perf_counter() - t)
print(f"torch {torch.__version__} {a.threads} thread(s): {clouds} clouds × {points} points, widths {widths}: "
      f"forward {fwd * 1e3:.3f} ms, forward + backward {allt * 1e3:.3f} ms")
