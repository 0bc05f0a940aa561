#!/usr/bin/env python3
"""PyTorch eager reference for crates/tensor/examples/norm_probe.rs: BatchNorm (+ ReLU),
add + ReLU and max-pool at the shapes of the width-16 ResNet-18 trunk at 64 px.
Usage: torch_norm_probe.py [BATCH] [REPS] --threads N."""
import argparse
import statistics
import time

import torch
import torch.nn.functional as F

p = argparse.ArgumentParser()
p.add_argument("args", nargs="*", type=int)
p.add_argument("--threads", type=int, default=1)
a = p.parse_args()
b, reps = (a.args + [128, 20][len(a.args):])[:2]
torch.set_num_threads(a.threads)
torch.manual_seed(0)


def med(f):
    v = []
    for _ in range(reps):
        t = time.perf_counter()
        f()
        v.append(time.perf_counter() - t)
    return statistics.median(v) * 1e3


tf = tb = 0.0
for c, s in [(16, 32), (16, 16), (32, 8), (64, 4), (128, 2)]:
    x = torch.randn(b, c, s, s, requires_grad=True)
    w = torch.randn(c, requires_grad=True)
    bias = torch.randn(c, requires_grad=True)
    r = torch.randn(b, c, s, s)
    for relu in [True, False]:
        def f():
            o = F.batch_norm(x, None, None, w, bias, training=True, eps=1e-5)
            return F.relu(o) if relu else o
        fwd = med(lambda: f())
        def fb():
            (f() * r).sum().backward()
        allt = med(fb)
        name = "bn+relu" if relu else "bn"
        print(f"{name:8} [{b}, {c}, {s}, {s}]: forward {fwd:.3f} ms, forward + backward {allt:.3f} ms")
        tf += fwd
        tb += allt
    y = torch.randn(b, c, s, s, requires_grad=True)
    fwd = med(lambda: F.relu(x + y))
    allt = med(lambda: (F.relu(x + y) * r).sum().backward())
    print(f"add_relu [{b}, {c}, {s}, {s}]: forward {fwd:.3f} ms, forward + backward {allt:.3f} ms")
x = torch.randn(b, 16, 32, 32, requires_grad=True)
r = torch.randn(b, 16, 16, 16)
fwd = med(lambda: F.max_pool2d(x, 3, 2, 1))
allt = med(lambda: (F.max_pool2d(x, 3, 2, 1) * r).sum().backward())
print(f"maxpool  [{b}, 16, 32, 32]: forward {fwd:.3f} ms, forward + backward {allt:.3f} ms")
print(f"bn shapes total: forward {tf:.3f} ms, forward + backward {tb:.3f} ms")
