#!/usr/bin/env python3
"""Independent NumPy reference for BASELINES.md §0.4 (learning2listen block) and the
convolutional front shared by CodeTalker and ProbTalk3D, written from the spec text:
replicate-padded Conv1d k5 -> LeakyReLU(0.2) -> InstanceNorm over time (no affine, eps 1e-5)
-> Linear -> sinusoidal PE; then one pre-LN block with the hidden^-0.5 logit scale and the
tanh GELU. Writes crates/baselines/tests/fixtures/l2l_block.json (weights in, outputs out).

    python3 tools/l2l_reference.py
"""
import json, math, os
import numpy as np

rng = np.random.default_rng(20261216)
T, D, H, FF = 6, 8, 2, 12

def r(*s):
    return (rng.standard_normal(s) * 0.5).astype(np.float64)

x = r(T, D)
conv_w = r(D, D, 5) * 0.5  # (out, in, k)
conv_b = r(D)
lin_w = r(D, D)            # x @ lin_w + lin_b
lin_b = r(D)
qkv_w = r(D, 3 * D)
proj_w, proj_b = r(D, D), r(D)
fc1_w, fc1_b = r(D, FF), r(FF)
fc2_w, fc2_b = r(FF, D), r(D)

def sinusoid(t, d):
    pe = np.zeros((t, d))
    for pos in range(t):
        for k in range(0, d, 2):
            f = math.exp(-k * math.log(10000.0) / d)
            pe[pos, k] = math.sin(pos * f)
            if k + 1 < d:
                pe[pos, k + 1] = math.cos(pos * f)
    return pe

def front(x):
    p = np.concatenate([x[:1], x[:1], x, x[-1:], x[-1:]], 0)  # replicate pad 2
    y = np.zeros((T, D))
    for t in range(T):
        win = p[t:t + 5]                                       # (5, in)
        y[t] = np.einsum('oik,ki->o', conv_w, win) + conv_b
    y = np.where(y > 0, y, 0.2 * y)
    m = y.mean(0, keepdims=True)
    v = ((y - m) ** 2).mean(0, keepdims=True)
    y = (y - m) / np.sqrt(v + 1e-5)
    y = y @ lin_w + lin_b
    return y + sinusoid(T, D)

def ln(x):
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + 1e-5)

def gelu_tanh(x):
    return 0.5 * x * (1 + np.tanh(math.sqrt(2 / math.pi) * (x + 0.044715 * x ** 3)))

def block(x):
    h = ln(x) @ qkv_w
    q, k, v = h[:, :D], h[:, D:2 * D], h[:, 2 * D:]
    dh = D // H
    out = np.zeros((T, D))
    for i in range(H):
        s = slice(i * dh, (i + 1) * dh)
        logits = q[:, s] @ k[:, s].T / math.sqrt(D)  # the full width's scale
        w = np.exp(logits - logits.max(-1, keepdims=True))
        w /= w.sum(-1, keepdims=True)
        out[:, s] = w @ v[:, s]
    x = x + out @ proj_w + proj_b
    return x + gelu_tanh(ln(x) @ fc1_w + fc1_b) @ fc2_w + fc2_b

f = front(x)
b = block(f)
out = {k: np.asarray(v).ravel().tolist() for k, v in dict(
    x=x, conv_w=conv_w, conv_b=conv_b, lin_w=lin_w, lin_b=lin_b, qkv_w=qkv_w,
    proj_w=proj_w, proj_b=proj_b, fc1_w=fc1_w, fc1_b=fc1_b, fc2_w=fc2_w, fc2_b=fc2_b,
    front=f, block=b).items()}
out.update(T=T, D=D, H=H, FF=FF)
path = os.path.join(os.path.dirname(__file__), '..', 'crates', 'baselines', 'tests', 'fixtures', 'l2l_block.json')
with open(path, 'w') as fh:
    json.dump(out, fh)
print('wrote', os.path.normpath(path))
