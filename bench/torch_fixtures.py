#!/usr/bin/env python3
"""Generates the PyTorch reference fixtures that poco-tensor's tests compare against
(crates/tensor/tests/fixtures/*.safetensors, a few KB each).

Setup (once):  python3 -m venv .venv && .venv/bin/pip install torch numpy
Run:           .venv/bin/python bench/torch_fixtures.py

Every case records its inputs, the op's output y, and the gradients of sum(y · gy) for a
recorded random gy. Model weights for the ResNet and pooling cases are not stored: both sides
fill each tensor from the same formula of its name (see `formula_fill`), so only inputs and
outputs are saved. The safetensors files are written by hand (8-byte header length, JSON
header, little-endian data), so the `safetensors` package is not needed.
"""
import json
import math
import os
import struct

import numpy as np
import torch
import torch.nn.functional as F

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "tensor", "tests", "fixtures")


def write_safetensors(path, tensors):
    header = {}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name].detach().numpy() if torch.is_tensor(tensors[name]) else tensors[name],
                                 dtype="<f4")
        b = a.tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        blobs.append(b)
        offset += len(b)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
    print(f"wrote {path} ({8 + len(h) + offset} bytes, {len(tensors)} tensors)")


def name_phase(name):
    return sum((i + 1) * ord(c) for i, c in enumerate(name)) % 1000 * 0.01


def formula_fill(name, shape, scale=0.1):
    """value[j] = scale · sin(0.7·j + phase(name)); the Rust tests use the same formula."""
    n = int(np.prod(shape)) if len(shape) else 1
    j = np.arange(n, dtype=np.float64)
    return torch.tensor((scale * np.sin(0.7 * j + name_phase(name))).astype(np.float32).reshape(shape))


def grads(fn, inputs, gy_seed):
    """Runs fn on leaf copies of inputs; returns y and d(sum(y·gy))/d input for each."""
    leaves = [x.clone().requires_grad_(True) for x in inputs]
    y = fn(*leaves)
    g = torch.Generator().manual_seed(gy_seed)
    gy = torch.randn(y.shape, generator=g)
    y.backward(gy)
    return y.detach(), gy, [l.grad for l in leaves]


def ops_fixtures():
    g = torch.Generator().manual_seed(0)
    r = lambda *s: torch.randn(*s, generator=g)
    t = {}

    def case(prefix, fn, inputs, names, seed):
        y, gy, gs = grads(fn, inputs, seed)
        t[f"{prefix}.y"] = y
        t[f"{prefix}.gy"] = gy
        for n, x, gr in zip(names, inputs, gs):
            t[f"{prefix}.{n}"] = x
            t[f"{prefix}.d{n}"] = gr

    case("conv2d", lambda x, w, b: F.conv2d(x, w, b, 2, 1), [r(2, 3, 7, 7), r(4, 3, 3, 3) * 0.3, r(4)], ["x", "w", "b"], 1)
    case("conv1d", lambda x, w, b: F.conv1d(x, w, b, 1, 2), [r(2, 3, 9), r(5, 3, 5) * 0.3, r(5)], ["x", "w", "b"], 2)
    case("conv1d_s2", lambda x, w: F.conv1d(x, w, None, 2, 1), [r(2, 3, 8), r(4, 3, 3) * 0.3], ["x", "w"], 3)
    case("conv_transpose1d", lambda x, w, b: F.conv_transpose1d(x, w, b, 2, 1), [r(2, 4, 5), r(4, 3, 4) * 0.3, r(3)],
         ["x", "w", "b"], 4)
    case("max_pool2d", lambda x: F.max_pool2d(x, 3, 2, 1), [r(2, 3, 7, 7)], ["x"], 5)
    case("group_norm", lambda x, w, b: F.group_norm(x, 4, w, b, 1e-5), [r(2, 8, 5), r(8), r(8)], ["x", "w", "b"], 6)
    case("layer_norm", lambda x, w, b: F.layer_norm(x, (6,), w, b, 1e-5), [r(3, 4, 6), r(6), r(6)], ["x", "w", "b"], 7)
    case("linear", lambda x, w, b: F.linear(x, w, b), [r(3, 5), r(4, 5), r(4)], ["x", "w", "b"], 8)
    case("mish", F.mish, [r(3, 7) * 3], ["x"], 9)
    case("silu", F.silu, [r(3, 7) * 3], ["x"], 10)
    case("softmax", lambda x: F.softmax(x, 1), [r(3, 7) * 2], ["x"], 11)
    case("log_softmax", lambda x: F.log_softmax(x, 0), [r(3, 7) * 2], ["x"], 12)
    case("matmul_batched", lambda a, b: a @ b, [r(2, 1, 3, 4), r(3, 4, 2)], ["a", "b"], 13)

    # Batch norm, training step then evaluation, as nn.BatchNorm2d (momentum 0.1, eps 1e-5).
    bn = torch.nn.BatchNorm2d(3)
    with torch.no_grad():
        bn.weight.copy_(r(3))
        bn.bias.copy_(r(3))
    x = r(4, 3, 3, 3)
    t["batch_norm.x"] = x
    t["batch_norm.w"] = bn.weight.detach().clone()
    t["batch_norm.b"] = bn.bias.detach().clone()
    bn.train()
    xl = x.clone().requires_grad_(True)
    y = bn(xl)
    gy = torch.randn(y.shape, generator=g)
    y.backward(gy)
    t["batch_norm.y_train"] = y.detach()
    t["batch_norm.gy"] = gy
    t["batch_norm.dx"] = xl.grad
    t["batch_norm.dw"] = bn.weight.grad
    t["batch_norm.db"] = bn.bias.grad
    t["batch_norm.running_mean"] = bn.running_mean.clone()
    t["batch_norm.running_var"] = bn.running_var.clone()
    bn.eval()
    with torch.no_grad():
        t["batch_norm.y_eval"] = bn(x)

    # AdamW, three steps with recorded gradients, Diffusion Policy's hyper-parameters but a
    # larger lr and weight decay so every term shows.
    p = torch.nn.Parameter(r(6))
    t["adamw.p0"] = p.detach().clone()
    opt = torch.optim.AdamW([p], lr=1e-2, betas=(0.95, 0.999), eps=1e-8, weight_decay=1e-2)
    for k in range(3):
        gk = r(6)
        p.grad = gk.clone()
        opt.step()
        t[f"adamw.g{k}"] = gk
        t[f"adamw.p{k + 1}"] = p.detach().clone()

    write_safetensors(os.path.join(OUT, "ops.safetensors"), t)


class Block(torch.nn.Module):
    """torchvision.models.resnet.BasicBlock (same attribute order)."""

    def __init__(self, cin, cout, stride, norm):
        super().__init__()
        self.conv1 = torch.nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = norm(cout)
        self.relu = torch.nn.ReLU()
        self.conv2 = torch.nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = norm(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = torch.nn.Sequential(torch.nn.Conv2d(cin, cout, 1, stride, bias=False), norm(cout))

    def forward(self, x):
        h = self.relu(self.bn1(self.conv1(x)))
        h = self.bn2(self.conv2(h))
        return self.relu(h + (x if self.downsample is None else self.downsample(x)))


class ResNet18(torch.nn.Module):
    """torchvision.models.resnet18 with a configurable width, norm and class count."""

    def __init__(self, width, norm, classes):
        super().__init__()
        self.conv1 = torch.nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = norm(width)
        self.relu = torch.nn.ReLU()
        self.maxpool = torch.nn.MaxPool2d(3, 2, 1)
        cin = width
        for i, m in enumerate([1, 2, 4, 8]):
            s = 1 if i == 0 else 2
            setattr(self, f"layer{i + 1}", torch.nn.Sequential(Block(cin, width * m, s, norm), Block(width * m, width * m, 1, norm)))
            cin = width * m
        self.avgpool = torch.nn.AdaptiveAvgPool2d(1)
        self.fc = torch.nn.Linear(8 * width, classes)

    def forward(self, x):
        h = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for i in range(4):
            h = getattr(self, f"layer{i + 1}")(h)
        return self.fc(torch.flatten(self.avgpool(h), 1))


def fill_model(model):
    with torch.no_grad():
        for name, v in model.state_dict().items():
            if name.endswith("num_batches_tracked"):
                continue
            f = formula_fill(name, list(v.shape))
            if name.endswith("running_var"):
                f = 1.0 + f.abs() * 5.0
            elif name.endswith("weight") and v.dim() == 1:  # norm scales around 1
                f = 1.0 + f
            v.copy_(f)


def model_fixtures():
    t = {}
    x = formula_fill("input", [2, 3, 32, 32], scale=1.0)  # not stored: the test rebuilds it
    for tag, norm in [("bn", torch.nn.BatchNorm2d), ("gn", lambda c: torch.nn.GroupNorm(c // 4, c))]:
        m = ResNet18(8, norm, 5)
        fill_model(m)
        m.eval()
        with torch.no_grad():
            t[f"resnet18_{tag}.logits"] = m(x)
        if tag == "bn":
            m.train()
            with torch.no_grad():
                t["resnet18_bn.logits_train"] = m(x)
                t["resnet18_bn.layer1.0.bn1.running_mean"] = m.layer1[0].bn1.running_mean.clone()
            # Training-mode BatchNorm over 2 values per channel (layer4 maps are 1×1 at 32 px) is
            # ill-conditioned: PyTorch's own f32 result is ~3e-4 off the exact one. Record the
            # f64 result so the test can hold poco to the same accuracy as PyTorch's f32.
            m64 = ResNet18(8, norm, 5).double()
            fill_model(m64)
            m64.train()
            with torch.no_grad():
                t["resnet18_bn.logits_train_f64"] = m64(x.double()).float()

    # Gradients of Σ logits·r through a training-mode ResNet-18 (width 8, 64×64 input so that
    # layer4's batch statistics cover 8 values per channel), for a selection of parameters;
    # computed in f32 (as PyTorch trains) and in f64 (the reference the test compares with).
    x64 = formula_fill("grad_input", [2, 3, 64, 64], scale=1.0)  # not stored
    r = formula_fill("grad_r", [2, 5], scale=1.0)
    picks = ["conv1.weight", "bn1.weight", "bn1.bias", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
             "layer3.0.downsample.1.weight", "layer4.1.bn2.weight", "fc.weight", "fc.bias"]
    for tag, norm in [("bn", torch.nn.BatchNorm2d), ("gn", lambda c: torch.nn.GroupNorm(c // 4, c))]:
        for dtype, suffix in [(torch.float32, ""), (torch.float64, "_f64")]:
            m = ResNet18(8, norm, 5).to(dtype)
            fill_model(m)
            m.train()
            (m(x64.to(dtype)) * r.to(dtype)).sum().backward()
            named = dict(m.named_parameters())
            for n in picks:
                t[f"resnet18_{tag}.grad{suffix}.{n}"] = named[n].grad.float()

    # robomimic SpatialSoftmax (num_kp 6, temperature 0.7, not learnable).
    feat = formula_fill("feat", [2, 4, 3, 5], scale=1.0)
    w = formula_fill("nets.weight", [6, 4, 1, 1], scale=1.0)
    b = formula_fill("nets.bias", [6], scale=1.0)
    h, wd = 3, 5
    pos_x, pos_y = np.meshgrid(np.linspace(-1.0, 1.0, wd), np.linspace(-1.0, 1.0, h))
    pos_x = torch.from_numpy(pos_x.reshape(1, h * wd)).float()
    pos_y = torch.from_numpy(pos_y.reshape(1, h * wd)).float()
    f = F.conv2d(feat, w, b).reshape(-1, h * wd)
    att = F.softmax(f / 0.7, dim=-1)
    ex = torch.sum(pos_x * att, dim=1, keepdim=True)
    ey = torch.sum(pos_y * att, dim=1, keepdim=True)
    t["spatial_softmax.feat"] = feat
    t["spatial_softmax.keypoints"] = torch.cat([ex, ey], 1).view(-1, 6, 2)

    # CLIP AttentionPool2d (embed 8, 2 heads, output 5) via F.multi_head_attention_forward.
    c, heads, out = 8, 2, 5
    xa = formula_fill("pool_in", [2, c, 3, 3], scale=1.0)
    pos = formula_fill("positional_embedding", [10, c], scale=0.5)
    W = {n: formula_fill(f"{n}.weight", [c if n != "c_proj" else out, c], scale=0.4) for n in ["q_proj", "k_proj", "v_proj", "c_proj"]}
    B = {n: formula_fill(f"{n}.bias", [c if n != "c_proj" else out], scale=0.2) for n in ["q_proj", "k_proj", "v_proj", "c_proj"]}
    xs = xa.flatten(start_dim=2).permute(2, 0, 1)  # NCHW -> (HW)NC
    xs = torch.cat([xs.mean(dim=0, keepdim=True), xs], dim=0)
    xs = xs + pos[:, None, :]
    y, _ = F.multi_head_attention_forward(
        query=xs[:1], key=xs, value=xs, embed_dim_to_check=c, num_heads=heads,
        q_proj_weight=W["q_proj"], k_proj_weight=W["k_proj"], v_proj_weight=W["v_proj"], in_proj_weight=None,
        in_proj_bias=torch.cat([B["q_proj"], B["k_proj"], B["v_proj"]]), bias_k=None, bias_v=None,
        add_zero_attn=False, dropout_p=0.0, out_proj_weight=W["c_proj"], out_proj_bias=B["c_proj"],
        use_separate_proj_weight=True, training=False, need_weights=False)
    t["attention_pool.x"] = xa
    t["attention_pool.y"] = y.squeeze(0)
    write_safetensors(os.path.join(OUT, "models.safetensors"), t)


if __name__ == "__main__":
    torch.set_num_threads(1)
    os.makedirs(OUT, exist_ok=True)
    ops_fixtures()
    model_fixtures()
