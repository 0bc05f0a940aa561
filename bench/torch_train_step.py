#!/usr/bin/env python3
"""PyTorch eager reference for one `poco train` optimiser step, for docs/benchmarks.md.

Builds the architecture of a poco policy config (configs/cpu/*.toml) from the reference modules of
bench/torch_encoders.py and bench/torch_unet.py and times one training step at the config's batch
size (or --batch): encoders on B·To observation steps, the conditional U-Net on noisy actions, an
MSE loss on its output, backward, AdamW (torch.optim.AdamW, betas and weight decay of the config).

What poco does the same way, so the comparison is like for like:
  - dual-branch PoCoDP3: the pose estimator is frozen and its outputs [T̂; c] are computed once
    per data set, so here the pose branch reads precomputed random [B·To, 6] poses and contact
    flags; the marker branch, point-cloud encoder, state MLP and contact attention train;
  - w/o PoseEst: the ResNet-18 tactile image encoder (BatchNorm) trains end to end on both
    fingers' images of every observation step;
  - DP3: PointNet + state MLP.
The diffusion noise, timesteps and targets are random (the cost does not depend on them); batch
assembly (gathering windows, normalising) is not included here, while poco's `poco train` step
figure includes it (measured apart in the bench, under a millisecond at batch 64).

Setup: python3 -m venv venv && venv/bin/pip install torch numpy
Example (from the repository root):
  venv/bin/python bench/torch_train_step.py --config configs/cpu/pocodp3.toml \
      --config configs/cpu/dp3.toml --threads 2 --json /tmp/torch_train.json
"""

import argparse
import json
import os
import statistics
import sys
import time
import tomllib

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_encoders as enc  # noqa: E402
import torch_policy as pol  # noqa: E402
import torch_unet as unet  # noqa: E402


class TrainEncoder(pol.Encoder):
    """torch_policy's encoder, batched, with the frozen pose estimator's outputs precomputed."""

    def __init__(self, cfg):
        super().__init__(cfg)
        if self.tactile == "dual_branch":
            del self.pose_estimator  # frozen; its outputs are inputs here, as in poco

    def batch_inputs(self, b):
        n = b * pol.OBS_STEPS
        x = dict(points=torch.randn(n, self.points, 3), state=torch.randn(n, pol.STATE_DIM),
                 markers_left=torch.rand(n, pol.MARKERS, 4), markers_right=torch.rand(n, pol.MARKERS, 4))
        if self.tactile == "dual_branch":
            x["pose"] = torch.randn(n, 6)
            x["contact"] = torch.ones(n, 1)
        elif self.tactile == "wo_pose_est":
            x["left"] = torch.rand(n, 3, self.size, self.size)
            x["right"] = torch.rand(n, 3, self.size, self.size)
        return x

    def forward(self, x):
        b = x["state"].shape[0] // pol.OBS_STEPS
        f_pc = self.pointnet(x["points"]) if self.has_pc else None
        if self.tactile == "none":
            fused = f_pc
        else:
            f_contact = self.contact(x["markers_left"], x["markers_right"])
            if self.tactile == "dual_branch":
                f_pose = self.pose_branch(x["pose"], x["contact"])
            else:
                f_pose = self.image_encoder(x["left"], x["right"])
            if self.fusion == "contact_attention":
                fused, _ = self.attention(f_pc, f_pose, f_contact)
            elif self.fusion == "concat":
                fused = torch.cat([f_pc, f_pose], dim=-1)
            else:
                fused = torch.cat([f_pc, f_pose, f_contact], dim=-1)
        return torch.cat([fused, self.state(x["state"])], dim=-1).reshape(b, -1)


def bench_config(path, args):
    with open(path, "rb") as f:
        cfg = tomllib.load(f)
    if pol.section(cfg, "image").get("encoder", "none") != "none" or \
            pol.section(cfg, "point_cloud").get("encoder") == "none":
        print(f"{path}: only point-cloud policies are implemented in this script; skipped")
        return None
    training = pol.section(cfg, "training")
    b = args.batch or training.get("batch_size", 256)
    encoder = TrainEncoder(cfg).train()
    x = encoder.batch_inputs(b)
    with torch.no_grad():
        cond_dim = encoder(x).shape[1]
    gen = pol.section(cfg, "generator")
    kind = gen.get("kind", "reference_guided")
    objective = gen.get("objective", "two_head")
    out_mult = 2 if kind == "reference_guided" and objective != "reference" else 1
    d = dict(pol.section(cfg, "denoiser"))
    if args.down_dims:
        d["down_dims"] = [int(v) for v in args.down_dims.split(",")]
    model = unet.ConditionalUnet1D(pol.ACTION_DIM, cond_dim, d.get("step_embed_dim", 128),
                                   d.get("down_dims", [512, 1024, 2048]), d.get("kernel_size", 5),
                                   out_mult=out_mult).train()
    params = list(encoder.parameters()) + list(model.parameters())
    betas = tuple(training.get("betas", [0.95, 0.999]))
    opt = torch.optim.AdamW(params, lr=training.get("lr", 1e-4), betas=betas,
                            weight_decay=training.get("weight_decay", 1e-6))
    target = torch.randn(b, pol.HORIZON, pol.ACTION_DIM * out_mult)

    def step():
        noisy = torch.randn(b, pol.HORIZON, pol.ACTION_DIM)
        t = torch.randint(0, 100, (b,)).float()
        out = model(noisy, t, encoder(x))
        loss = torch.nn.functional.mse_loss(out, target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    times = []
    for i in range(args.warmup + args.repeat):
        start = time.perf_counter()
        step()
        if i >= args.warmup:
            times.append(time.perf_counter() - start)
    med = statistics.median(times)
    row = dict(config=path, batch=b, threads=args.threads, torch=torch.__version__,
               step_median_ms=med * 1e3, step_min_ms=min(times) * 1e3, steps_per_s=1.0 / med,
               samples_per_s=b / med, repeat=args.repeat,
               parameters=sum(p.numel() for p in params))
    if args.profile:
        # Where PyTorch's step goes, op by op (self CPU time), to set beside POCO_PROFILE_OPS=1.
        from torch.profiler import ProfilerActivity, profile
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(10):
                step()
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))
    print(f"torch {torch.__version__} threads {args.threads} {path} batch {b}: "
          f"{row['step_median_ms']:.1f} ms per step median ({row['step_min_ms']:.1f} min) = "
          f"{row['steps_per_s']:.2f} steps/s, {row['samples_per_s']:.0f} samples/s, "
          f"{row['parameters']} parameters")
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", action="append", required=True)
    parser.add_argument("--batch", type=int, help="batch size (default: the config's training.batch_size)")
    parser.add_argument("--down-dims", help="override denoiser.down_dims, e.g. 64,128,256")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--json")
    parser.add_argument("--profile", action="store_true",
                        help="also print torch.profiler's per-op table over 10 steps (after the timing)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = []
    for path in args.config:
        row = bench_config(path, args)
        if row:
            rows.append(row)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
