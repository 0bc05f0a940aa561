"""Writes crates/tactile/tests/fixtures/ssim_reference.json: SSIM values of a few image pairs
computed independently of poco, for the cross-check test in crates/tactile/tests/ssim_reference.rs.

Two independent references per pair, both on the BT.601 grey image (Y = 0.299 R + 0.587 G + 0.114 B,
computed in float32 in the same order as poco):
  - pytorch-msssim 1.0.0 (`pytorch_msssim.ssim`, data_range 1, win_size 11, win_sigma 1.5,
    K (0.01, 0.03), valid windows), in float64; once with its own float32-built window
    ("msssim_default") and once with the same Gaussian built in float64 ("msssim_f64_window");
  - a direct numpy implementation that sums the full 2-D window at every valid position (no
    separable filtering), in float64 ("direct_numpy"); the script asserts it agrees.

Run (from the repository root):
    python -m venv /tmp/v && /tmp/v/bin/pip install torch numpy pytorch-msssim
    /tmp/v/bin/python bench/tactile_ssim_fixture.py
(on the project machine: PYTHONPATH=/work/targets/perception/pylib /work/venv/bin/python bench/tactile_ssim_fixture.py)
"""
import json
import os

import numpy as np
import torch
from pytorch_msssim import ssim as msssim_ssim

LUMA = [np.float32(0.299), np.float32(0.587), np.float32(0.114)]


def grey(img):  # img: float32 [3, h, w]
    return LUMA[0] * img[0] + LUMA[1] * img[1] + LUMA[2] * img[2]


def gauss(n=11, sigma=1.5):
    c = np.arange(n, dtype=np.float64) - n // 2
    g = np.exp(-(c ** 2) / (2 * sigma ** 2))
    return g / g.sum()


def ssim_direct(x, y, k1=0.01, k2=0.03, L=1.0):
    g = gauss()
    w2 = np.outer(g, g)
    n = len(g)
    c1, c2 = (k1 * L) ** 2, (k2 * L) ** 2
    h, wd = x.shape
    vals = []
    for i in range(h - n + 1):
        for j in range(wd - n + 1):
            px = x[i:i + n, j:j + n]
            py = y[i:i + n, j:j + n]
            mx, my = (w2 * px).sum(), (w2 * py).sum()
            sxx = (w2 * px * px).sum() - mx * mx
            syy = (w2 * py * py).sum() - my * my
            sxy = (w2 * px * py).sum() - mx * my
            vals.append(((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2)))
    return float(np.mean(vals))


def main():
    rng = np.random.default_rng(20240611)
    cases = []

    # 1. Two unrelated random images.
    a = rng.random((3, 16, 20), dtype=np.float32)
    b = rng.random((3, 16, 20), dtype=np.float32)
    cases.append(("random_pair", a, b))

    # 2. A smooth gel-like background against itself plus sensor noise.
    h, w = 24, 28
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 0.45 + 0.1 * u / w + 0.05 * np.sin(v / 3.0)
    ref = np.stack([base, base * 0.95, base * 1.05]).astype(np.float32)
    noisy = (ref + rng.normal(0, 0.02, ref.shape)).astype(np.float32)
    cases.append(("background_with_noise", ref, noisy))

    # 3. The same background with a pressed disc shaded by its normal.
    h, w = 32, 36
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 0.45 + 0.1 * u / w
    ref = np.stack([base, base, base]).astype(np.float32)
    du, dv = u - 17.0, v - 15.0
    disc = (du ** 2 + dv ** 2) < 8.0 ** 2
    pressed = ref.copy()
    for ch, gain in enumerate([0.3, 0.25, 0.35]):
        pressed[ch] += np.where(disc, gain * du / 8.0, 0.0).astype(np.float32)
    pressed = (pressed + rng.normal(0, 0.01, pressed.shape)).astype(np.float32)
    cases.append(("pressed_disc", ref, pressed))

    out = {"generator": "bench/tactile_ssim_fixture.py", "pytorch_msssim": "1.0.0", "cases": []}
    for name, x, y in cases:
        gx, gy = grey(x), grey(y)
        tx = torch.from_numpy(gx.astype(np.float64))[None, None]
        ty = torch.from_numpy(gy.astype(np.float64))[None, None]
        default = msssim_ssim(tx, ty, data_range=1.0, win_size=11, win_sigma=1.5, K=(0.01, 0.03)).item()
        win = torch.from_numpy(gauss())[None, None, None]
        f64win = msssim_ssim(tx, ty, data_range=1.0, win=win, K=(0.01, 0.03)).item()
        direct = ssim_direct(gx.astype(np.float64), gy.astype(np.float64))
        assert abs(direct - f64win) < 1e-12, (name, direct, f64win)
        print(f"{name}: msssim {default:.12f}  msssim(f64 window) {f64win:.15f}  direct {direct:.15f}")
        out["cases"].append({
            "name": name,
            "width": int(x.shape[2]),
            "height": int(x.shape[1]),
            "a": [float(str(t)) for t in x.ravel()],  # shortest text that round-trips the f32
            "b": [float(str(t)) for t in y.ravel()],
            "msssim_default": default,
            "msssim_f64_window": f64win,
            "direct_numpy": direct,
        })
    path = os.path.join(os.path.dirname(__file__), "..", "crates", "tactile", "tests", "fixtures", "ssim_reference.json")
    with open(path, "w") as f:
        json.dump(out, f)
    print("wrote", os.path.normpath(path))


if __name__ == "__main__":
    main()
