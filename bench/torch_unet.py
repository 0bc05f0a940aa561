#!/usr/bin/env python3
"""PyTorch reference for poco-diffusion's ConditionalUnet1D.

Diffusion Policy's 1-D conditional U-Net, written here from its architecture description
(docs/methods.md §1; docs/design.md §6) with the exact state-dict names of
Diffusion Policy / DP3 (`diffusion_step_encoder.1.weight`, `down_modules.0.0.blocks.0.block.0.weight`,
`down_modules.0.0.cond_encoder.1.weight`, `down_modules.0.2.conv.weight`, `mid_modules.…`,
`up_modules.…`, `final_conv.0.block.0.weight`, `final_conv.1.bias`), so a checkpoint of either
loads into it unchanged.

Three jobs:

  fixture  write tiny configurations' weights plus an input/output pair to safetensors, for the
           Rust test that checks poco's U-Net against this one (crates/diffusion/tests/fixtures/)
  count    print the parameter count of a configuration
  time     time the forward pass (eval mode, inference_mode) at given batch sizes

Setup (only torch and numpy are needed; safetensors is written by hand below):

  python3 -m venv venv && venv/bin/pip install torch numpy

Examples (from the repository root):

  /work/venv/bin/python bench/torch_unet.py fixture --out crates/diffusion/tests/fixtures
  /work/venv/bin/python bench/torch_unet.py count --down-dims 512,1024,2048 --input-dim 4 --global-cond 256
  /work/venv/bin/python bench/torch_unet.py time --down-dims 128,256,512 --batch 1,64 --threads 2
"""

import argparse
import json
import math
import os
import struct
import statistics
import time

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    """d/2 frequencies exp(-ln(10000)·i/(d/2-1)); output [sin, cos] (d values)."""

    def __init__(self, dim):
        super().__init__()
        self.dim = dim

    def forward(self, x):
        half = self.dim // 2
        scale = math.log(10000) / (half - 1)
        freqs = torch.exp(torch.arange(half, device=x.device, dtype=torch.float32) * -scale)
        angles = x.float()[:, None] * freqs[None, :]
        return torch.cat((angles.sin(), angles.cos()), dim=-1)


class Conv1dBlock(nn.Module):
    """Conv1d(k, padding k//2) -> GroupNorm(n_groups) -> Mish, held in `block`."""

    def __init__(self, inp, out, kernel_size, n_groups=8):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(inp, out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out),
            nn.Mish(),
        )

    def forward(self, x):
        return self.block(x)


class Downsample1d(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.conv = nn.Conv1d(dim, dim, 3, 2, 1)

    def forward(self, x):
        return self.conv(x)


class Upsample1d(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.conv = nn.ConvTranspose1d(dim, dim, 4, 2, 1)

    def forward(self, x):
        return self.conv(x)


class ConditionalResidualBlock1D(nn.Module):
    """Conv1dBlock -> FiLM from Mish->Linear(cond) -> Conv1dBlock -> + residual (1x1 conv if the
    channel count changes). FiLM is h*scale + bias (scale: first C outputs, bias: next C) when
    cond_predict_scale, else h + bias."""

    def __init__(self, inp, out, cond_dim, kernel_size, n_groups, cond_predict_scale):
        super().__init__()
        self.blocks = nn.ModuleList(
            [
                Conv1dBlock(inp, out, kernel_size, n_groups),
                Conv1dBlock(out, out, kernel_size, n_groups),
            ]
        )
        self.cond_predict_scale = cond_predict_scale
        self.out_channels = out
        cond_channels = 2 * out if cond_predict_scale else out
        # Index 1 is the Linear, so its parameters are cond_encoder.1.{weight,bias}.
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, cond_channels), nn.Unflatten(-1, (-1, 1)))
        self.residual_conv = nn.Conv1d(inp, out, 1) if inp != out else nn.Identity()

    def forward(self, x, cond):
        h = self.blocks[0](x)
        embed = self.cond_encoder(cond)
        if self.cond_predict_scale:
            embed = embed.reshape(embed.shape[0], 2, self.out_channels, 1)
            h = embed[:, 0] * h + embed[:, 1]
        else:
            h = h + embed
        h = self.blocks[1](h)
        return h + self.residual_conv(x)


class ConditionalUnet1D(nn.Module):
    """Input (B, H, Da), timestep (B,), global_cond (B, C) -> (B, H, Da*out_mult).

    out_mult = 1 is Diffusion Policy's network; poco's reference-guided generator uses 2 (two
    heads). Parameter names do not depend on it."""

    def __init__(self, input_dim, global_cond_dim, dsed, down_dims, kernel_size, n_groups=8,
                 cond_predict_scale=True, out_mult=1):
        super().__init__()
        all_dims = [input_dim] + list(down_dims)
        start_dim = down_dims[0]
        self.diffusion_step_encoder = nn.Sequential(
            SinusoidalPosEmb(dsed), nn.Linear(dsed, 4 * dsed), nn.Mish(), nn.Linear(4 * dsed, dsed)
        )
        cond_dim = dsed + global_cond_dim
        in_out = list(zip(all_dims[:-1], all_dims[1:]))
        block = lambda i, o: ConditionalResidualBlock1D(i, o, cond_dim, kernel_size, n_groups, cond_predict_scale)
        mid = all_dims[-1]
        self.mid_modules = nn.ModuleList([block(mid, mid), block(mid, mid)])
        self.down_modules = nn.ModuleList()
        for ind, (dim_in, dim_out) in enumerate(in_out):
            last = ind == len(in_out) - 1
            self.down_modules.append(
                nn.ModuleList([block(dim_in, dim_out), block(dim_out, dim_out),
                               nn.Identity() if last else Downsample1d(dim_out)])
            )
        self.up_modules = nn.ModuleList()
        for dim_in, dim_out in reversed(in_out[1:]):
            # Every up level upsamples (DP's is_last test never fires).
            self.up_modules.append(
                nn.ModuleList([block(2 * dim_out, dim_in), block(dim_in, dim_in), Upsample1d(dim_in)])
            )
        self.final_conv = nn.Sequential(
            Conv1dBlock(start_dim, start_dim, kernel_size, n_groups), nn.Conv1d(start_dim, input_dim * out_mult, 1)
        )

    def forward(self, sample, timestep, global_cond):
        x = sample.transpose(1, 2)
        feature = torch.cat([self.diffusion_step_encoder(timestep), global_cond], dim=-1)
        skips = []
        for res1, res2, down in self.down_modules:
            x = res2(res1(x, feature), feature)
            skips.append(x)
            x = down(x)
        for m in self.mid_modules:
            x = m(x, feature)
        for res1, res2, up in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            x = up(res2(res1(x, feature), feature))
        return self.final_conv(x).transpose(1, 2)


def write_safetensors(path, tensors, metadata):
    """The safetensors layout: u64 LE header length, JSON header, raw little-endian data."""
    header = {"__metadata__": {k: str(v) for k, v in metadata.items()}}
    blobs = []
    offset = 0
    for name, tensor in tensors.items():
        data = tensor.detach().contiguous().to(torch.float32).numpy().astype("<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(tensor.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    raw = json.dumps(header, separators=(",", ":")).encode()
    raw += b" " * (-len(raw) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(raw)))
        f.write(raw)
        for blob in blobs:
            f.write(blob)
    os.replace(tmp, path)


FIXTURES = {
    # Three levels, FiLM scale+bias, kernel 5: Diffusion Policy's topology at toy width.
    "unet_tiny_film": dict(input_dim=3, global_cond_dim=6, dsed=16, down_dims=[8, 16, 24], kernel_size=5,
                           cond_predict_scale=True, out_mult=1, horizon=8, batch=2),
    # Two levels, bias-only FiLM, kernel 3, two output heads (2·Da channels).
    "unet_tiny_bias_two_heads": dict(input_dim=2, global_cond_dim=5, dsed=8, down_dims=[16, 24], kernel_size=3,
                                     cond_predict_scale=False, out_mult=2, horizon=6, batch=3),
}


def build(cfg):
    return ConditionalUnet1D(cfg["input_dim"], cfg["global_cond_dim"], cfg["dsed"], cfg["down_dims"],
                             cfg["kernel_size"], 8, cfg["cond_predict_scale"], cfg["out_mult"])


def cmd_fixture(args):
    os.makedirs(args.out, exist_ok=True)
    for name, cfg in FIXTURES.items():
        torch.manual_seed(args.seed)
        model = build(cfg).eval()
        with torch.no_grad():
            # GroupNorm starts as weight 1, bias 0; perturb so a swapped or ignored affine shows.
            for module in model.modules():
                if isinstance(module, nn.GroupNorm):
                    module.weight.add_(0.2 * torch.randn_like(module.weight))
                    module.bias.add_(0.2 * torch.randn_like(module.bias))
        b, h, da = cfg["batch"], cfg["horizon"], cfg["input_dim"]
        sample = torch.randn(b, h, da)
        timestep = torch.tensor([3.0, 57.0, 99.0][:b])
        cond = torch.randn(b, cfg["global_cond_dim"])
        with torch.no_grad():
            output = model(sample, timestep, cond)
        tensors = dict(model.state_dict())
        tensors["fixture.sample"] = sample
        tensors["fixture.timestep"] = timestep
        tensors["fixture.global_cond"] = cond
        tensors["fixture.output"] = output
        meta = {k: json.dumps(v) for k, v in cfg.items()}
        meta["parameters"] = sum(p.numel() for p in model.parameters())
        path = os.path.join(args.out, name + ".safetensors")
        write_safetensors(path, tensors, meta)
        print(f"{path}: {meta['parameters']} parameters, {os.path.getsize(path)} bytes")


def parse_dims(text):
    return [int(x) for x in text.split(",")]


def cmd_count(args):
    model = ConditionalUnet1D(args.input_dim, args.global_cond, args.dsed, parse_dims(args.down_dims), args.kernel)
    n = sum(p.numel() for p in model.parameters())
    print(f"down_dims {args.down_dims} k {args.kernel} dsed {args.dsed} Da {args.input_dim} "
          f"cond {args.global_cond}: {n} parameters ({n / 1e6:.2f} M)")


def cmd_time(args):
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    dims = parse_dims(args.down_dims)
    model = ConditionalUnet1D(args.input_dim, args.global_cond, args.dsed, dims, args.kernel).eval()
    results = []
    for batch in parse_dims(args.batch):
        sample = torch.randn(batch, args.horizon, args.input_dim)
        timestep = torch.full((batch,), 50.0)
        cond = torch.randn(batch, args.global_cond)
        with torch.inference_mode():
            for _ in range(args.warmup):
                model(sample, timestep, cond)
            times = []
            repeat = args.repeat if batch == 1 else max(2, args.repeat // 8)
            cpu_start = time.process_time()
            for _ in range(repeat):
                start = time.perf_counter()
                model(sample, timestep, cond)
                times.append(time.perf_counter() - start)
            cpu = (time.process_time() - cpu_start) / repeat
        median = statistics.median(times)
        row = dict(down_dims=dims, batch=batch, threads=args.threads, median_ms=median * 1e3,
                   min_ms=min(times) * 1e3, cpu_ms=cpu * 1e3, samples_per_s=batch / median, repeats=repeat,
                   torch=torch.__version__)
        results.append(row)
        print(f"torch {torch.__version__} threads {args.threads} down_dims {dims} batch {batch}: "
              f"median {median * 1e3:.2f} ms, min {min(times) * 1e3:.2f} ms, CPU {cpu * 1e3:.2f} ms/call, "
              f"{batch / median:.1f} samples/s "
              f"({repeat} runs)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("fixture")
    p.add_argument("--out", default="crates/diffusion/tests/fixtures")
    p.add_argument("--seed", type=int, default=0)
    for name in ("count", "time"):
        q = sub.add_parser(name)
        q.add_argument("--down-dims", default="128,256,512")
        q.add_argument("--kernel", type=int, default=5)
        q.add_argument("--dsed", type=int, default=128)
        q.add_argument("--input-dim", type=int, default=10)
        q.add_argument("--global-cond", type=int, default=256)
        if name == "time":
            q.add_argument("--horizon", type=int, default=16)
            q.add_argument("--batch", default="1,64")
            q.add_argument("--threads", type=int, default=2)
            q.add_argument("--warmup", type=int, default=3)
            q.add_argument("--repeat", type=int, default=20)
            q.add_argument("--json")
    args = parser.parse_args()
    {"fixture": cmd_fixture, "count": cmd_count, "time": cmd_time}[args.cmd](args)


if __name__ == "__main__":
    main()
