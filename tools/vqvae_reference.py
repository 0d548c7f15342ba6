"""Independent NumPy reference for the stage-1 building blocks (SPEC.md §3) and the writer of
crates/vqvae2's fixtures.

    python3 tools/vqvae_reference.py     # rewrites crates/vqvae2/tests/fixtures/blocks.json

Every block is computed on the *unpadded* sequence, the way PyTorch would run it on one clip:
Conv1d(k=3, padding=1, padding_mode="replicate") → InstanceNorm1d(affine, eps 1e-5) →
LeakyReLU(0.2) → MaxPool1d(2, ceil_mode=True); ConvTranspose1d(k=3, stride=2, padding=1,
output_padding=1) → InstanceNorm1d → LeakyReLU; and the quantizer's arg-min codes and loss.
The Rust side runs the same weights on a padded batch and must agree on the valid frames.
"""
import json
import os

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "vqvae2", "tests", "fixtures")


def conv1d_replicate(x, w, b):
    # x (C_in, T), w (C_out, C_in, 3)
    xp = np.concatenate([x[:, :1], x, x[:, -1:]], axis=1)
    T = x.shape[1]
    out = np.zeros((w.shape[0], T))
    for t in range(T):
        out[:, t] = np.einsum("oik,ik->o", w, xp[:, t:t + 3]) + b
    return out


def conv_transpose1d(x, w, b):
    # x (C_in, T), w (C_in, C_out, 3); stride 2, padding 1, output_padding 1 → 2T
    cin, T = x.shape
    cout = w.shape[1]
    full = np.zeros((cout, 2 * (T - 1) + 3 + 1))
    for i in range(T):
        for k in range(3):
            full[:, 2 * i + k] += x[:, i] @ w[:, :, k]
    return full[:, 1:1 + 2 * T] + b[:, None]


def instance_norm(x, g, b, eps=1e-5):
    m = x.mean(axis=1, keepdims=True)
    v = x.var(axis=1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * g[:, None] + b[:, None]


def lrelu(x):
    return np.where(x > 0, x, 0.2 * x)


def maxpool_ceil(x):
    T = x.shape[1]
    return np.stack([x[:, 2 * i:min(2 * i + 2, T)].max(axis=1) for i in range((T + 1) // 2)], axis=1)


def main():
    rng = np.random.default_rng(3)
    cin, cout, T, L = 5, 4, 12, 9
    x = rng.normal(0, 1, (cin, L))
    w = rng.normal(0, 0.4, (cout, cin, 3))
    b = rng.normal(0, 0.1, cout)
    g = rng.uniform(0.5, 1.5, cout)
    be = rng.normal(0, 0.1, cout)
    down = maxpool_ceil(lrelu(instance_norm(conv1d_replicate(x, w, b), g, be)))

    Lu = 5
    xu = rng.normal(0, 1, (cout, Lu))
    wt = rng.normal(0, 0.4, (cout, 3, 3))
    bt = rng.normal(0, 0.1, 3)
    gu = rng.uniform(0.5, 1.5, 3)
    bu = rng.normal(0, 0.1, 3)
    up = lrelu(instance_norm(conv_transpose1d(xu, wt, bt), gu, bu))

    K, D, N = 5, 4, 7
    codebook = rng.uniform(-1, 1, (K, D))
    z = rng.normal(0, 1, (N, D))
    valid = np.array([1, 1, 1, 1, 1, 0, 0], dtype=float)
    d2 = ((z[:, None, :] - codebook[None]) ** 2).sum(-1)
    idx = d2.argmin(1)
    q = codebook[idx]
    per = ((z - q) ** 2).sum(1)
    loss = (per * valid).sum() / (valid.sum() * D) * (1 + 0.25)

    os.makedirs(OUT, exist_ok=True)
    f = lambda a: np.asarray(a, dtype=np.float32).astype(float).tolist()
    data = dict(
        down=dict(T=T, L=L, x=f(x), w=f(w), b=f(b), gamma=f(g), beta=f(be), out=f(down)),
        up=dict(L=Lu, x=f(xu), w=f(wt), b=f(bt), gamma=f(gu), beta=f(bu), out=f(up)),
        quant=dict(codebook=f(codebook), z=f(z), valid=f(valid), indices=idx.tolist(), loss=float(loss),
                   d2=f(d2)),
    )
    with open(os.path.join(OUT, "blocks.json"), "w") as fh:
        json.dump(data, fh)
    print("wrote blocks.json")


if __name__ == "__main__":
    main()
