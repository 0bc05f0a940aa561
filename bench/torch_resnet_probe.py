#!/usr/bin/env python3
"""PyTorch eager reference for crates/tensor/examples/resnet_probe.rs: one training pass
(forward, sum-of-products loss, backward) of the ResNet-18 trunk of bench/torch_encoders.py
(BatchNorm, train mode). Usage: torch_resnet_probe.py [BATCH] [SIZE] [WIDTH] [REPS] --threads N."""

import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_encoders as enc  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("args", nargs="*", type=int)
p.add_argument("--threads", type=int, default=2)
a = p.parse_args()
b, size, width, reps = (a.args + [256, 64, 16, 10][len(a.args):])[:4]
torch.set_num_threads(a.threads)
torch.manual_seed(0)
net = enc.ResNet18Features(width).train()
x = torch.randn(b, 3, size, size)
r = torch.randn_like(net(x))
fwd, allt = [], []
for _ in range(reps + 2):
    t = time.perf_counter()
    loss = (net(x) * r).sum()
    f = time.perf_counter() - t
    net.zero_grad(set_to_none=True)
    loss.backward()
    fwd.append(f)
    allt.append(time.perf_counter() - t)
fwd, allt = fwd[2:], allt[2:]
print(f"PyTorch {torch.__version__} ResNet-18 w{width} {size}px batch {b} ({a.threads} threads): "
      f"forward best {min(fwd)*1e3:.1f} ms median {statistics.median(fwd)*1e3:.1f} ms; "
      f"forward + backward best {min(allt)*1e3:.1f} ms median {statistics.median(allt)*1e3:.1f} ms")


def shapes(size, w):
    half = lambda n: (n + 1) // 2
    s1 = half(half(size))
    s2, s3, s4 = half(s1), half(half(s1)), half(half(half(s1)))
    return [(3, w, 7, 2, size, 1), (w, w, 3, 1, s1, 4), (w, 2 * w, 3, 2, s1, 1), (w, 2 * w, 1, 2, s1, 1),
            (2 * w, 2 * w, 3, 1, s2, 3), (2 * w, 4 * w, 3, 2, s2, 1), (2 * w, 4 * w, 1, 2, s2, 1),
            (4 * w, 4 * w, 3, 1, s3, 3), (4 * w, 8 * w, 3, 2, s3, 1), (4 * w, 8 * w, 1, 2, s3, 1),
            (8 * w, 8 * w, 3, 1, s4, 3)]


tf = ta = 0.0
for c, o, k, s, hw, n in shapes(size, width):
    x = torch.randn(b, c, hw, hw, requires_grad=True)
    w = torch.randn(o, c, k, k, requires_grad=True)
    y = torch.nn.functional.conv2d(x, w, None, s, k // 2)
    r = torch.randn_like(y)
    fb, ab = 1e9, 1e9
    for _ in range(reps + 2):
        t = time.perf_counter()
        y = torch.nn.functional.conv2d(x, w, None, s, k // 2)
        f = time.perf_counter() - t
        loss = (y * r).sum()
        t2 = time.perf_counter()
        x.grad = w.grad = None
        loss.backward()
        fb, ab = min(fb, f), min(ab, f + time.perf_counter() - t2)
    tf, ta = tf + fb * n, ta + ab * n
    print(f"conv {c:>4}→{o:<4} k{k} s{s} {hw:>3}² ×{n}: forward {fb*1e3:8.3f} ms, forward + backward {ab*1e3:8.3f} ms")
print(f"sum over the trunk: forward {tf*1e3:.1f} ms, forward + backward {ta*1e3:.1f} ms")
