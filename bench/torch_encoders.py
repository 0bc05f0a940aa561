#!/usr/bin/env python3
"""PyTorch reference for poco's perception encoders (poco-pointcloud, poco-tactile, poco-fusion).

The same architectures as the Rust crates, written from their descriptions (docs/design.md §3–5,
docs/methods.md §4 and §6, PoCoDP3 eqs. 1–8) with the Rust parameter names, which
for the DP3 encoder are DP3's own (`mlp.0.weight`, `final_projection.0.weight`, `state_mlp.0.weight`):

  PointNetXYZ        DP3's PointNetEncoderXYZ: per-point 3→64→128→256 (Linear→LayerNorm→ReLU),
                     max-pool, final_projection Linear 256→64 → LayerNorm
  PointNetXYZRGB     DP3's PointNetEncoderXYZRGB: 6→64→128→256 (LN+ReLU) →512 (plain), max-pool,
                     Linear 512→64 → LayerNorm
  StateMlp           Linear(state, 64) → ReLU → Linear(64, 64)
  ContactBranch      per-marker (u_ref, v_ref, u_cur, v_cur) → PointNetXYZ-like encoder with 4 inputs
                     (shared by both fingers) → 64 each → concat 128 → Linear → F_contact 64
  PoseBranch         [T̂; c] (7) → Linear 64 → ReLU → Linear 64 → ReLU → Linear 64 = F_pose
  ContactAttention   eqs. 5–8: F̂ = LayerNorm(F + E) per modality, Q = F_contact W_Q,
                     K/V = [F̂_pc, F̂_pose] W_K/W_V (two tokens), α = softmax(Q Kᵀ / √64), F_fus = Σ α V
  PoseEstimator      eqs. 1–2: ResNet-18 (torchvision layout, configurable width, no fc) shared by both
                     fingers → CLIP-style AttentionPool2d → 64 per finger → gated fusion
                     g = σ(W_g[F_l; F_r] + b_g) → head Linear 64→64 → ReLU → Linear 64→6

Jobs:
  fixture  write each module's weights, an input/output pair, and the gradient of
           L = Σ output·direction (a stored random direction) for every parameter, to safetensors,
           for the Rust tests that check poco's modules against these (crates/*/tests/fixtures/)
  time     batch-1 latency with two observation steps (eval mode, inference_mode)

Setup: python3 -m venv venv && venv/bin/pip install torch numpy
Examples (from the repository root):
  /work/venv/bin/python bench/torch_encoders.py fixture
  /work/venv/bin/python bench/torch_encoders.py time --threads 2
"""

import argparse
import json
import math
import os
import statistics
import struct
import time

import torch
from torch import nn


class PointNetXYZ(nn.Module):
    def __init__(self, in_channels=3, widths=(64, 128, 256), out=64):
        super().__init__()
        layers = []
        c = in_channels
        for w in widths:
            layers += [nn.Linear(c, w), nn.LayerNorm(w), nn.ReLU()]
            c = w
        self.mlp = nn.Sequential(*layers)
        self.final_projection = nn.Sequential(nn.Linear(c, out), nn.LayerNorm(out))

    def forward(self, x):  # [B, N, C] -> [B, out]
        return self.final_projection(self.mlp(x).max(dim=1).values)


class PointNetXYZRGB(nn.Module):
    def __init__(self, in_channels=6, out=64):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(in_channels, 64), nn.LayerNorm(64), nn.ReLU(),
            nn.Linear(64, 128), nn.LayerNorm(128), nn.ReLU(),
            nn.Linear(128, 256), nn.LayerNorm(256), nn.ReLU(),
            nn.Linear(256, 512),
        )
        self.final_projection = nn.Sequential(nn.Linear(512, out), nn.LayerNorm(out))

    def forward(self, x):
        return self.final_projection(self.mlp(x).max(dim=1).values)


class StateMlp(nn.Module):
    def __init__(self, state_dim, hidden=64, out=64):
        super().__init__()
        self.state_mlp = nn.Sequential(nn.Linear(state_dim, hidden), nn.ReLU(), nn.Linear(hidden, out))

    def forward(self, s):
        return self.state_mlp(s)


class ContactBranch(nn.Module):
    def __init__(self, out=64):
        super().__init__()
        self.marker_encoder = PointNetXYZ(in_channels=4, out=out)
        self.projection = nn.Linear(2 * out, out)

    def forward(self, left, right):  # [B, M, 4] each -> [B, 64]
        return self.projection(torch.cat([self.marker_encoder(left), self.marker_encoder(right)], dim=-1))


class PoseBranch(nn.Module):
    def __init__(self, hidden=64, out=64):
        super().__init__()
        self.pose_mlp = nn.Sequential(nn.Linear(7, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                      nn.Linear(hidden, out))

    def forward(self, pose, c):  # pose [B, 6], c [B, 1]; the pose is zeroed where c = 0
        return self.pose_mlp(torch.cat([pose * c, c], dim=-1))


class ContactAttention(nn.Module):
    def __init__(self, dim=64):
        super().__init__()
        self.embed_pc = nn.Parameter(torch.zeros(dim))
        self.embed_pose = nn.Parameter(torch.zeros(dim))
        self.norm_pc = nn.LayerNorm(dim)
        self.norm_pose = nn.LayerNorm(dim)
        self.w_q = nn.Linear(dim, dim, bias=False)
        self.w_k = nn.Linear(dim, dim, bias=False)
        self.w_v = nn.Linear(dim, dim, bias=False)
        self.dim = dim

    def forward(self, f_pc, f_pose, f_contact):
        tokens = torch.stack([self.norm_pc(f_pc + self.embed_pc), self.norm_pose(f_pose + self.embed_pose)], dim=1)
        q = self.w_q(f_contact).unsqueeze(1)  # [B, 1, d]
        k = self.w_k(tokens)  # [B, 2, d]
        v = self.w_v(tokens)
        alpha = torch.softmax((q @ k.transpose(1, 2)) / math.sqrt(self.dim), dim=-1)  # [B, 1, 2]
        return (alpha @ v).squeeze(1), alpha.squeeze(1)


class BasicBlock(nn.Module):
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
        out = torch.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        identity = x if self.downsample is None else self.downsample(x)
        return torch.relu(out + identity)


class ResNet18Features(nn.Module):
    """torchvision's resnet18 up to layer4 (no avgpool, no fc), base width w."""

    def __init__(self, w=64):
        super().__init__()
        self.conv1 = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        cin = w
        for i, mult in enumerate([1, 2, 4, 8]):
            cout = w * mult
            stride = 1 if i == 0 else 2
            setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(cin, cout, stride), BasicBlock(cout, cout, 1)))
            cin = cout

    def forward(self, x):
        x = self.maxpool(torch.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class AttentionPool2d(nn.Module):
    """CLIP's AttentionPool2d: the mean token (plus positional embeddings) queries all tokens."""

    def __init__(self, spatial, channels, heads, out):
        super().__init__()
        self.positional_embedding = nn.Parameter(torch.randn(spatial + 1, channels) / channels ** 0.5)
        self.q_proj = nn.Linear(channels, channels)
        self.k_proj = nn.Linear(channels, channels)
        self.v_proj = nn.Linear(channels, channels)
        self.c_proj = nn.Linear(channels, out)
        self.heads = heads

    def forward(self, x):  # [B, C, H, W]
        b, c = x.shape[:2]
        t = x.flatten(2).transpose(1, 2)  # [B, HW, C]
        t = torch.cat([t.mean(dim=1, keepdim=True), t], dim=1) + self.positional_embedding
        n, h = t.shape[1], self.heads
        q = self.q_proj(t[:, :1]).reshape(b, 1, h, c // h).transpose(1, 2)
        k = self.k_proj(t).reshape(b, n, h, c // h).transpose(1, 2)
        v = self.v_proj(t).reshape(b, n, h, c // h).transpose(1, 2)
        alpha = torch.softmax(q @ k.transpose(2, 3) / math.sqrt(c // h), dim=-1)
        return self.c_proj((alpha @ v).reshape(b, c))


class GatedFusion(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.gate = nn.Linear(2 * d, d)

    def forward(self, l, r):
        g = torch.sigmoid(self.gate(torch.cat([l, r], dim=-1)))
        return g * l + (1 - g) * r


class TactileImageEncoder(nn.Module):
    def __init__(self, size=84, w=64, heads=None, d=64):
        super().__init__()
        self.backbone = ResNet18Features(w)
        f = size
        for _ in range(5):
            f = (f + 1) // 2
        self.pool = AttentionPool2d(f * f, 8 * w, heads or max(1, 8 * w // 64), d)
        self.fusion = GatedFusion(d)

    def forward(self, left, right):
        b = left.shape[0]
        pooled = self.pool(self.backbone(torch.cat([left, right], dim=0)))
        return self.fusion(pooled[:b], pooled[b:])


class PoseEstimator(nn.Module):
    def __init__(self, size=84, w=64, heads=None, d=64, hidden=64):
        super().__init__()
        self.encoder = TactileImageEncoder(size, w, heads, d)
        self.head = nn.Sequential(nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, 6))

    def forward(self, left, right):
        return self.head(self.encoder(left, right))


def write_safetensors(path, tensors, metadata):
    """The safetensors layout: u64 LE header length, JSON header, raw little-endian f32 data."""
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


def perturb_norms(model):
    """LayerNorm starts at weight 1, bias 0 and embeddings at 0: perturb them so that a swapped or
    ignored affine, or a missing embedding, shows in the output."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "norm" in name or "embed" in name or p.dim() == 1:
                p.add_(0.3 * torch.randn_like(p))


def pose_estimator_job(seed):
    torch.manual_seed(seed)
    pe = PoseEstimator(size=32, w=8, heads=2, d=16, hidden=12).eval()
    with torch.no_grad():
        # Eval-mode BatchNorm uses running statistics: make them non-trivial.
        for m in pe.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.copy_(0.2 * torch.randn_like(m.running_mean))
                m.running_var.copy_(0.5 + torch.rand_like(m.running_var))
                m.num_batches_tracked.fill_(7)
    return ("crates/tactile/tests/fixtures", "pose_estimator_tiny", pe,
            lambda: (torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32)),
            dict(image_size=32, base_width=8, heads=2, feature_dim=16, head_hidden=12))


def cmd_fixture(args):
    torch.manual_seed(args.seed)
    jobs = []
    pc = PointNetXYZ().eval()
    jobs.append(("crates/pointcloud/tests/fixtures", "dp3_xyz", pc, lambda: (torch.randn(2, 37, 3),), {}))
    rgb = PointNetXYZRGB().eval()
    jobs.append(("crates/pointcloud/tests/fixtures", "dp3_xyzrgb", rgb, lambda: (torch.randn(2, 29, 6),), {}))
    st = StateMlp(9).eval()
    jobs.append(("crates/pointcloud/tests/fixtures", "state_mlp", st, lambda: (torch.randn(3, 9),), {}))
    cb = ContactBranch().eval()
    jobs.append(("crates/tactile/tests/fixtures", "contact_branch", cb,
                 lambda: (torch.rand(2, 121, 4) * 2 - 1, torch.rand(2, 121, 4) * 2 - 1), {}))
    pb = PoseBranch().eval()
    jobs.append(("crates/tactile/tests/fixtures", "pose_branch", pb,
                 lambda: (torch.randn(3, 6), torch.tensor([[1.0], [0.0], [1.0]])), {}))
    ca = ContactAttention().eval()
    jobs.append(("crates/fusion/tests/fixtures", "contact_attention", ca,
                 lambda: (torch.randn(3, 64), torch.randn(3, 64), torch.randn(3, 64)), {}))
    jobs.append(None)  # the pose estimator is built after the others, from its own seed
    for job in jobs:
        if job is None:
            job = pose_estimator_job(args.seed + 1)
        folder, name, model, make_inputs, meta = job
        perturb_norms(model)
        inputs = make_inputs()
        out = model(*inputs)
        main_out = out[0] if isinstance(out, tuple) else out
        # Gradients of L = Σ output·direction with respect to every parameter, by autograd.
        direction = torch.randn_like(main_out)
        model.zero_grad()
        (main_out * direction).sum().backward()
        tensors = {k: v.detach() for k, v in model.state_dict().items()}
        for i, x in enumerate(inputs):
            tensors[f"fixture.input{i}"] = x
        tensors["fixture.output"] = main_out.detach()
        if isinstance(out, tuple):
            tensors["fixture.attention"] = out[1].detach()
        tensors["fixture.direction"] = direction
        for pname, p in model.named_parameters():
            tensors[f"fixture.grad.{pname}"] = p.grad
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, name + ".safetensors")
        meta = dict(meta, parameters=sum(p.numel() for p in model.parameters()), seed=args.seed)
        write_safetensors(path, tensors, meta)
        print(f"{path}: {meta['parameters']} parameters, {os.path.getsize(path)} bytes")


def timed(fn, warmup, repeat):
    with torch.inference_mode():
        for _ in range(warmup):
            fn()
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def cmd_time(args):
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    to = args.obs_steps
    rows = []

    def report(name, fn):
        med, lo = timed(fn, args.warmup, args.repeat)
        rows.append(dict(name=name, median_ms=med * 1e3, min_ms=lo * 1e3, threads=args.threads, obs_steps=to,
                         torch=torch.__version__))
        print(f"torch {torch.__version__} threads {args.threads} {name}: median {med * 1e3:.3f} ms, "
              f"min {lo * 1e3:.3f} ms ({args.repeat} runs)")

    pc = PointNetXYZ().eval()
    points = torch.randn(to, args.points, 3)
    report(f"dp3_xyz_{args.points}pts", lambda: pc(points))
    rgb = PointNetXYZRGB().eval()
    points6 = torch.randn(to, args.points, 6)
    report(f"dp3_xyzrgb_{args.points}pts", lambda: rgb(points6))
    cb = ContactBranch().eval()
    left = torch.rand(to, 121, 4)
    right = torch.rand(to, 121, 4)
    report("contact_branch_121_markers", lambda: cb(left, right))
    ca = ContactAttention().eval()
    f = torch.randn(to, 64)
    report("contact_attention", lambda: ca(f, f, f))
    for size in args.pose_sizes:
        pe = PoseEstimator(size=size).eval()
        left = torch.rand(to, 3, size, size)
        right = torch.rand(to, 3, size, size)
        report(f"pose_estimator_{size}px", lambda: pe(left, right))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("fixture")
    p.add_argument("--seed", type=int, default=0)
    q = sub.add_parser("time")
    q.add_argument("--threads", type=int, default=2)
    q.add_argument("--obs-steps", type=int, default=2)
    q.add_argument("--points", type=int, default=512)
    q.add_argument("--warmup", type=int, default=10)
    q.add_argument("--repeat", type=int, default=200)
    q.add_argument("--pose-sizes", type=int, nargs="*", default=[32, 84, 224])
    q.add_argument("--json")
    args = parser.parse_args()
    {"fixture": cmd_fixture, "time": cmd_time}[args.cmd](args)


if __name__ == "__main__":
    main()
