#!/usr/bin/env python3
"""PyTorch re-implementation of poco's batch-1 policy inference path, for `poco bench` numbers.

Reads a poco policy config (TOML, the files of configs/cpu and configs/paper) and builds the same
architecture from the reference modules of bench/torch_encoders.py and bench/torch_unet.py:

  encoders   per observation step (To = 2): DP3 PointNet on Np points + state MLP; for the
             dual-branch tactile encoder the frozen pose estimator (ResNet-18 + attention pooling +
             gated fusion + head) on both fingers' images, the [T̂; c] pose MLP, the marker branch
             (both fingers' 11×11 markers) and contact attention (or concatenation); for
             w/o PoseEst a ResNet-18 tactile image encoder in place of the estimator
  denoising  the conditional U-Net called `steps` times with the sampler's update (DDIM,
             reference-guided with two heads, or flow matching Euler steps)

and times one action chunk per call, split into encoders and denoising like poco's
`Policy::predict`. Weights are random (latency does not depend on them); this is a timing
reference, not a numerical one (the encoders and U-Net are checked numerically against these
same modules by the crates' fixture tests). The image baseline (dp) is not implemented here.

Setup: python3 -m venv venv && venv/bin/pip install torch numpy
Example (from the repository root):
  /work/venv/bin/python bench/torch_policy.py --config configs/cpu/pocodp3.toml --config configs/cpu/dp3.toml \
      --threads 2 --repeat 20 --json /tmp/torch_policy.json
"""

import argparse
import json
import math
import os
import statistics
import sys
import time
import tomllib

import torch
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_encoders as enc  # noqa: E402
import torch_unet as unet  # noqa: E402

ACTION_DIM = 10
STATE_DIM = 10
MARKERS = 121
HORIZON = 16
OBS_STEPS = 2


def section(cfg, name):
    return cfg.get(name, {})


class Encoder(nn.Module):
    """The observation encoder of a poco config (no image baseline)."""

    def __init__(self, cfg):
        super().__init__()
        pc = section(cfg, "point_cloud")
        t = section(cfg, "tactile")
        st = section(cfg, "state")
        self.points = pc.get("points", 512)
        self.has_pc = pc.get("encoder", "dp3") == "dp3"
        out = pc.get("out_dim", 64)
        self.pointnet = enc.PointNetXYZ(widths=tuple(pc.get("widths", [64, 128, 256])), out=out)
        self.state = enc.StateMlp(STATE_DIM, st.get("hidden", 64), st.get("out_dim", 64))
        self.tactile = t.get("encoder", "dual_branch")
        self.size = t.get("image_size", 84)
        d = t.get("feature_dim", 64)
        w = t.get("resnet_width", 64)
        if self.tactile != "none":
            self.contact = enc.ContactBranch(out=d)
            widths = tuple(t.get("marker_widths", [64, 128, 256]))
            self.contact.marker_encoder = enc.PointNetXYZ(in_channels=4, widths=widths, out=d)
        if self.tactile == "dual_branch":
            self.pose_estimator = enc.PoseEstimator(size=self.size, w=w, d=d, hidden=t.get("pose_head_hidden", 64))
            self.pose_branch = enc.PoseBranch(hidden=d, out=d)
        elif self.tactile == "wo_pose_est":
            self.image_encoder = enc.TactileImageEncoder(size=self.size, w=w, d=d)
        self.fusion = section(cfg, "fusion").get("kind", "contact_attention")
        if self.fusion == "contact_attention":
            self.attention = enc.ContactAttention(dim=d)

    def inputs(self):
        n = OBS_STEPS
        x = dict(points=torch.randn(n, self.points, 3), state=torch.randn(n, STATE_DIM),
                 left=torch.rand(n, 3, self.size, self.size), right=torch.rand(n, 3, self.size, self.size),
                 markers_left=torch.rand(n, MARKERS, 4), markers_right=torch.rand(n, MARKERS, 4))
        return x

    def forward(self, x):
        parts = []
        f_pc = self.pointnet(x["points"]) if self.has_pc else None
        if self.tactile == "none":
            fused = f_pc
        else:
            f_contact = self.contact(x["markers_left"], x["markers_right"])
            if self.tactile == "dual_branch":
                pose = self.pose_estimator(x["left"], x["right"])
                c = torch.ones(pose.shape[0], 1)
                f_pose = self.pose_branch(pose, c)
            elif self.tactile == "wo_pose_est":
                f_pose = self.image_encoder(x["left"], x["right"])
            else:
                f_pose = None
            if self.fusion == "contact_attention":
                fused, _ = self.attention(f_pc, f_pose, f_contact)
            elif self.fusion == "concat":
                fused = torch.cat([f_pc, f_pose], dim=-1)
            elif self.fusion == "concat_contact":
                fused = torch.cat([f_pc, f_pose, f_contact], dim=-1)
            else:
                fused = torch.cat([t for t in (f_pc, f_pose, f_contact) if t is not None], dim=-1)
        parts.append(fused)
        parts.append(self.state(x["state"]))
        return torch.cat(parts, dim=-1).reshape(1, -1)  # [1, To · (fused + state)]


def default_steps(gen):
    kind = gen.get("kind", "reference_guided")
    return {"ddpm": 100, "ddim": 15, "reference_guided": 5, "flow_matching": 5}[kind]


def sampler(kind, model, cond, steps):
    """One chunk: `steps` U-Net calls and the sampler's update (timing-faithful, schedules
    simplified: the values of the coefficients do not change the cost)."""
    x = torch.randn(1, HORIZON, ACTION_DIM)
    if kind == "reference_guided":
        grid = torch.linspace(100, 0, steps + 1)
        for i in range(steps):
            t, s = grid[i], grid[i + 1]
            out = model(x, t.reshape(1), cond)
            a_ref, eps = out[..., :ACTION_DIM].clamp(-1, 1), out[..., ACTION_DIM:]
            x = x - (t - s) / 100 * a_ref - (torch.sqrt(t / 100) - torch.sqrt(s / 100)) * eps
        return x
    if kind == "flow_matching":
        for i in range(steps):
            v = model(x, torch.tensor([i / steps * 100.0]), cond)
            x = x + v / steps
        return x
    # DDIM (η = 0) on the leading grid, squared-cosine ᾱ.
    def alpha_bar(t):
        return math.cos((t / 100 + 0.008) / 1.008 * math.pi / 2) ** 2
    stride = max(1, 100 // steps)
    ts = [k * stride for k in range(steps)][::-1]
    for i, t in enumerate(ts):
        eps = model(x, torch.tensor([float(t)]), cond)
        a_t = alpha_bar(t)
        a_s = alpha_bar(ts[i + 1]) if i + 1 < len(ts) else 1.0
        x0 = ((x - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)).clamp(-1, 1)
        x = math.sqrt(a_s) * x0 + math.sqrt(1 - a_s) * eps
    return x


def bench_config(path, steps_list, args):
    with open(path, "rb") as f:
        cfg = tomllib.load(f)
    if section(cfg, "image").get("encoder", "none") != "none" or section(cfg, "point_cloud").get("encoder") == "none":
        print(f"{path}: the image baseline is not implemented in this script; skipped")
        return []
    encoder = Encoder(cfg).eval()
    x = encoder.inputs()
    with torch.inference_mode():
        cond = encoder(x)
    gen = section(cfg, "generator")
    kind = gen.get("kind", "reference_guided")
    d = section(cfg, "denoiser")
    out_mult = 2 if kind == "reference_guided" else 1
    model = unet.ConditionalUnet1D(ACTION_DIM, cond.shape[1], d.get("step_embed_dim", 128),
                                   d.get("down_dims", [512, 1024, 2048]), d.get("kernel_size", 5),
                                   out_mult=out_mult).eval()
    rows = []
    for steps in steps_list or [section(cfg, "sampling").get("steps", default_steps(gen))]:
        encode, denoise = [], []
        with torch.inference_mode():
            for call in range(args.warmup + args.repeat):
                start = time.perf_counter()
                cond = encoder(x)
                mid = time.perf_counter()
                sampler(kind, model, cond, steps)
                end = time.perf_counter()
                if call >= args.warmup:
                    encode.append(mid - start)
                    denoise.append(end - mid)
        total = [a + b for a, b in zip(encode, denoise)]
        q95 = lambda v: statistics.quantiles(v, n=20)[-1] if len(v) >= 2 else v[0]
        row = dict(config=path, generator=kind, steps=steps, threads=args.threads, torch=torch.__version__,
                   encode_median_ms=statistics.median(encode) * 1e3, denoise_median_ms=statistics.median(denoise) * 1e3,
                   total_median_ms=statistics.median(total) * 1e3, total_p95_ms=q95(total) * 1e3,
                   total_min_ms=min(total) * 1e3, per_step_ms=statistics.median(denoise) * 1e3 / steps,
                   repeat=args.repeat)
        rows.append(row)
        print(f"torch {torch.__version__} threads {args.threads} {path} {kind} steps {steps}: encoders "
              f"{row['encode_median_ms']:.1f} ms, denoising {row['denoise_median_ms']:.1f} ms "
              f"({row['per_step_ms']:.2f} ms/step), total {row['total_median_ms']:.1f} ms median, "
              f"{row['total_min_ms']:.1f} ms min")
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", required=True)
    parser.add_argument("--steps", type=int, action="append", default=[])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = []
    for path in args.config:
        rows += bench_config(path, args.steps, args)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
