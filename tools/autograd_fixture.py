#!/usr/bin/env python3
"""Regenerate crates/drogue-nn/tests/fixtures/autograd_mpdcnn_tiny.json.

A tiny MPDCNN (12x12 input; conv 2@3, 3@2, 2@1, 2@1; 4 hidden units) written in numpy and
differentiated by HIPS autograd, an independent automatic-differentiation framework: the
fixture holds its weights (named as the Rust checkpoint keys, row-major), inputs, targets,
the loss of equation 1 and every gradient, so the Rust backward pass is checked against a
framework's autograd without the framework installed.

    python3 -m venv .venv && .venv/bin/pip install autograd numpy
    .venv/bin/python tools/autograd_fixture.py
"""
import json
import pathlib

import autograd.numpy as np
from autograd import grad
import numpy as onp

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates/drogue-nn/tests/fixtures/autograd_mpdcnn_tiny.json"
SEED = 20261212
N, S = 3, 12
CONVS = [(2, 3), (3, 2), (2, 1), (2, 1)]  # (channels, kernel)
HIDDEN = 4


def conv(x, w, b):
    # x: [C, N, H, W]; w: [O, C, k, k]; valid cross-correlation, stride 1.
    o, c, k, _ = w.shape
    h, wd = x.shape[2] - k + 1, x.shape[3] - k + 1
    out = 0.0
    for ky in range(k):
        for kx in range(k):
            patch = x[:, :, ky:ky + h, kx:kx + wd]            # [C, N, h, w]
            out = out + np.einsum("oc,cnyx->onyx", w[:, :, ky, kx], patch)
    return out + b[:, None, None, None]


def pool(x):
    c, n, h, w = x.shape
    x = x[:, :, : h // 2 * 2, : w // 2 * 2].reshape(c, n, h // 2, 2, w // 2, 2)
    return np.max(np.max(x, axis=5), axis=3)


def branch(p, name, images):
    x = images[None, :, :, :]
    flats = []
    for i in range(4):
        z = conv(x, p[f"{name}.conv{i + 1}.weight"], p[f"{name}.conv{i + 1}.bias"])
        t = np.tanh(z)
        if i < 3:
            x = pool(np.abs(t))
        else:
            x = t
        if i >= 2:
            # [C, N, h, w] -> [N, C*h*w] (channel-major per sample)
            flats.append(np.transpose(x, (1, 0, 2, 3)).reshape(x.shape[1], -1))
    return np.concatenate(flats, axis=1)


def head(p, name, features):
    h = np.tanh(features @ p[f"{name}.fc1.weight"].T + p[f"{name}.fc1.bias"])
    return h @ p[f"{name}.fc2.weight"].T + p[f"{name}.fc2.bias"]


def loss(p, images, targets):
    f = np.concatenate([branch(p, "inner", images), branch(p, "outer", images)], axis=1)
    inner = head(p, "inner_head", f)
    outer = head(p, "outer_head", f)
    n = images.shape[0]
    return (np.sum((inner - targets[:, :32]) ** 2) + np.sum((outer - targets[:, 32:]) ** 2)) / (2.0 * n)


def main():
    rng = onp.random.default_rng(SEED)
    p = {}
    for name in ("inner", "outer"):
        cin = 1
        for i, (c, k) in enumerate(CONVS):
            bound = 1 / onp.sqrt(cin * k * k)
            p[f"{name}.conv{i + 1}.weight"] = rng.uniform(-bound, bound, (c, cin, k, k))
            p[f"{name}.conv{i + 1}.bias"] = rng.uniform(-bound, bound, (c,))
            cin = c
    features = 2 * (2 * 1 * 1 + 2 * 1 * 1)
    for name, outputs in (("inner_head", 32), ("outer_head", 64)):
        p[f"{name}.fc1.weight"] = rng.uniform(-0.5, 0.5, (HIDDEN, features))
        p[f"{name}.fc1.bias"] = rng.uniform(-0.5, 0.5, (HIDDEN,))
        p[f"{name}.fc2.weight"] = rng.uniform(-0.5, 0.5, (outputs, HIDDEN))
        p[f"{name}.fc2.bias"] = rng.uniform(-0.5, 0.5, (outputs,))
    images = rng.uniform(0, 1, (N, S, S))
    targets = rng.uniform(0, 1, (N, 96))
    value = float(loss(p, images, targets))
    g = grad(loss)(p, images, targets)
    doc = {
        "generator": "tools/autograd_fixture.py (HIPS autograd)",
        "seed": SEED,
        "config": {"input": S, "convs": [{"channels": c, "kernel": k} for c, k in CONVS], "hidden": HIDDEN},
        "images": images.ravel().tolist(),
        "targets": targets.ravel().tolist(),
        "loss": value,
        "parameters": {k: v.ravel().tolist() for k, v in p.items()},
        "gradients": {k: onp.asarray(v).ravel().tolist() for k, v in g.items()},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc) + "\n")
    print(f"loss {value:.6f}, {len(p)} tensors -> {OUT}")


if __name__ == "__main__":
    main()
