#!/usr/bin/env python3
"""PyTorch / numpy reference timings for poco-tensor's benchmarks (same shapes as
`cargo bench -p poco-tensor`).

Setup (once):   python3 -m venv .venv && .venv/bin/pip install torch numpy
Run:            .venv/bin/python bench/torch_tensor.py            # torch, 2 threads
numpy GEMM:     env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE .venv/bin/python bench/torch_tensor.py --numpy-gemm
                (the machine sets those two variables; with them OpenBLAS runs at half speed —
                unset them for this one command only, see docs/benchmarks.md)

Prints one line per case: name, median milliseconds, GFLOP/s where meaningful. Medians over
`--reps` timed repetitions after warm-up.
"""
import argparse
import statistics
import time

import numpy as np


def timeit(fn, reps, warmup=3, min_time=0.0):
    for _ in range(warmup):
        fn()
    ts = []
    t_end = time.perf_counter() + min_time
    while len(ts) < reps or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def report(name, secs, flops=None):
    ms = secs * 1e3
    if flops:
        print(f"{name:48s} {ms:10.4f} ms  {flops / secs / 1e9:7.1f} GFLOP/s", flush=True)
    else:
        print(f"{name:48s} {ms:10.4f} ms", flush=True)


# ResNet-18 convolutions for 84×84 inputs (torchvision layout): (name, cin, cout, k, stride, pad, in_hw)
RESNET_CONVS = [
    ("conv1 3-64 k7 s2 84", 3, 64, 7, 2, 3, 84),
    ("layer1 64-64 k3 s1 21", 64, 64, 3, 1, 1, 21),
    ("layer2.0 64-128 k3 s2 21", 64, 128, 3, 2, 1, 21),
    ("layer2 128-128 k3 s1 11", 128, 128, 3, 1, 1, 11),
    ("layer2.ds 64-128 k1 s2 21", 64, 128, 1, 2, 0, 21),
    ("layer3.0 128-256 k3 s2 11", 128, 256, 3, 2, 1, 11),
    ("layer3 256-256 k3 s1 6", 256, 256, 3, 1, 1, 6),
    ("layer4.0 256-512 k3 s2 6", 256, 512, 3, 2, 1, 6),
    ("layer4 512-512 k3 s1 3", 512, 512, 3, 1, 1, 3),
]
# Distinct U-Net conv1d shapes (cin, cout, length), kernel 5, padding 2.
UNET_CONV1D = [(256, 256, 16), (512, 512, 8), (1024, 1024, 4), (512, 1024, 8)]
LINEARS = [(256, 256), (512, 512), (1024, 1024), (2048, 512)]
GEMM_N = [256, 512, 1024, 2048]
BATCH = 32


def conv_out(hw, k, s, p):
    return (hw + 2 * p - k) // s + 1


def run_torch(reps):
    import torch
    import torch.nn.functional as F

    torch.set_num_threads(2)
    torch.manual_seed(0)
    print(f"# torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"mkldnn {torch.backends.mkldnn.is_available()}", flush=True)
    for n in GEMM_N:
        a = torch.randn(n, n)
        b = torch.randn(n, n)
        report(f"gemm {n}", timeit(lambda: a @ b, reps, min_time=0.5), 2 * n**3)

    for name, cin, cout, k, s, p, hw in RESNET_CONVS:
        x = torch.randn(BATCH, cin, hw, hw)
        w = torch.randn(cout, cin, k, k) * 0.05
        ho = conv_out(hw, k, s, p)
        flops = 2 * BATCH * cout * ho * ho * cin * k * k
        with torch.no_grad():
            report(f"conv2d fwd {name}", timeit(lambda: F.conv2d(x, w, None, s, p), reps), flops)
        # Forward + backward: weight gradient always, input gradient except for the stem
        # (its input is data).
        xg = x.clone().requires_grad_(name.startswith("conv1") is False)
        wg = w.clone().requires_grad_(True)
        gy = torch.randn(BATCH, cout, ho, ho)

        def fb():
            y = F.conv2d(xg, wg, None, s, p)
            y.backward(gy)
            wg.grad = None
            xg.grad = None

        mult = 2 if name.startswith("conv1") else 3
        report(f"conv2d fwd+bwd {name}", timeit(fb, reps), mult * flops)

    # The whole ResNet-18 trunk (BatchNorm, training mode) at 84×84, batch 32.
    model = resnet18_trunk(torch)
    x = torch.randn(BATCH, 3, 84, 84)

    def trunk_fb():
        y = model(x)
        y.sum().backward()
        model.zero_grad(set_to_none=True)

    with torch.no_grad():
        model.eval()
        report("resnet18 trunk fwd eval b32 84", timeit(lambda: model(x), max(3, reps // 2)))
    model.train()
    report("resnet18 trunk fwd+bwd train b32 84", timeit(trunk_fb, max(3, reps // 2)))

    for cin, cout, L in UNET_CONV1D:
        w = torch.randn(cout, cin, 5) * 0.02
        b = torch.randn(cout)
        for batch in (1, 64):
            x = torch.randn(batch, cin, L)
            flops = 2 * batch * cout * L * cin * 5
            with torch.no_grad():
                report(f"conv1d fwd b{batch} {cin}-{cout} L{L}",
                       timeit(lambda: F.conv1d(x, w, b, 1, 2), reps * 5, min_time=0.3), flops)
        x = torch.randn(64, cin, L, requires_grad=True)
        wg = w.clone().requires_grad_(True)
        bg = b.clone().requires_grad_(True)
        gy = torch.randn(64, cout, L)

        def fb1():
            y = F.conv1d(x, wg, bg, 1, 2)
            y.backward(gy)
            x.grad = None
            wg.grad = None
            bg.grad = None

        report(f"conv1d fwd+bwd b64 {cin}-{cout} L{L}", timeit(fb1, reps), 3 * 2 * 64 * cout * L * cin * 5)

    for fin, fout in LINEARS:
        lin = torch.nn.Linear(fin, fout)
        x = torch.randn(1, fin)
        with torch.no_grad():
            report(f"linear b1 {fin}-{fout}", timeit(lambda: lin(x), reps * 20, min_time=0.3), 2 * fin * fout)


def resnet18_trunk(torch):
    """torchvision's ResNet-18 up to the last feature map (BatchNorm), written out so no
    torchvision install is needed."""
    nn = torch.nn

    class Block(nn.Module):
        def __init__(self, cin, cout, stride):
            super().__init__()
            self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
            self.bn1 = nn.BatchNorm2d(cout)
            self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
            self.bn2 = nn.BatchNorm2d(cout)
            self.downsample = None
            if stride != 1 or cin != cout:
                self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

        def forward(self, x):
            h = torch.relu(self.bn1(self.conv1(x)))
            h = self.bn2(self.conv2(h))
            return torch.relu(h + (x if self.downsample is None else self.downsample(x)))

    class Trunk(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
            self.bn1 = nn.BatchNorm2d(64)
            layers = []
            cin = 64
            for i, c in enumerate([64, 128, 256, 512]):
                s = 1 if i == 0 else 2
                layers.append(nn.Sequential(Block(cin, c, s), Block(c, c, 1)))
                cin = c
            self.layers = nn.Sequential(*layers)

        def forward(self, x):
            h = torch.relu(self.bn1(self.conv1(x)))
            h = torch.nn.functional.max_pool2d(h, 3, 2, 1)
            return self.layers(h)

    return Trunk()


def run_numpy_gemm(reps):
    print(f"# numpy {np.__version__}", flush=True)
    try:
        cfg = np.show_config(mode="dicts")
        print(f"# blas {cfg['Build Dependencies']['blas']['name']}", flush=True)
    except Exception:  # older numpy
        pass
    rng = np.random.default_rng(0)
    for n in GEMM_N:
        a = rng.standard_normal((n, n), dtype=np.float32)
        b = rng.standard_normal((n, n), dtype=np.float32)
        report(f"numpy gemm {n}", timeit(lambda: a @ b, reps, min_time=0.5), 2 * n**3)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--numpy-gemm", action="store_true", help="only the numpy/OpenBLAS GEMM")
    ap.add_argument("--reps", type=int, default=20)
    args = ap.parse_args()
    if args.numpy_gemm:
        run_numpy_gemm(args.reps)
    else:
        run_torch(args.reps)
