#!/usr/bin/env python3
"""Tiny random HuBERT and wav2vec 2.0 checkpoints in Hugging Face layout, with reference
outputs from an independent NumPy implementation (numpy + safetensors, no torch).

Writes crates/speech/tests/fixtures/{hubert_tiny,wav2vec2_large_tiny}/ with config.json,
model.safetensors, preprocessor_config.json, and reference.json (input, last hidden state,
hidden state of every layer).
  hubert_tiny:          Base layout — group norm in the first conv layer, post-LN Transformer,
                        feature-projection layer norm, weight_g/weight_v positional conv.
  wav2vec2_large_tiny:  Large "stable layer norm" layout — layer norm in every conv layer,
                        pre-LN Transformer, parametrizations.weight.original0/1 naming,
                        `wav2vec2.` key prefix, normalised input.
"""
import json, os
import numpy as np
from math import erf
from safetensors.numpy import save_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "crates/speech/tests/fixtures")
gelu = np.vectorize(lambda x: 0.5 * x * (1.0 + erf(x / np.sqrt(2.0))))


def layer_norm(x, w, b, eps=1e-5):
    m = x.mean(-1, keepdims=True)
    v = ((x - m) ** 2).mean(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * w + b


def conv1d(x, w, b, stride=1, pad=0, groups=1):
    # x (C_in, T), w (C_out, C_in/groups, K)
    if pad:
        x = np.pad(x, ((0, 0), (pad, pad)))
    c_out, cig, k = w.shape
    t_out = (x.shape[1] - k) // stride + 1
    out = np.zeros((c_out, t_out))
    og = c_out // groups
    for g in range(groups):
        xs = x[g * cig:(g + 1) * cig]
        cols = np.stack([xs[:, i * stride:i * stride + k] for i in range(t_out)])  # (T, cig, k)
        out[g * og:(g + 1) * og] = np.einsum("tik,oik->ot", cols, w[g * og:(g + 1) * og])
    if b is not None:
        out += b[:, None]
    return out


def forward(cfg, W, audio):
    p = lambda n: W[n].astype(np.float64)
    x = audio.astype(np.float64)
    if cfg["_normalize"]:
        x = (x - x.mean()) / np.sqrt(x.var() + 1e-7)
    h = x[None, :]
    for i, (c, k, s) in enumerate(zip(cfg["conv_dim"], cfg["conv_kernel"], cfg["conv_stride"])):
        pre = f"feature_extractor.conv_layers.{i}."
        h = conv1d(h, p(pre + "conv.weight"), p(pre + "conv.bias") if cfg["conv_bias"] else None, stride=s)
        if cfg["feat_extract_norm"] == "layer":
            h = layer_norm(h.T, p(pre + "layer_norm.weight"), p(pre + "layer_norm.bias")).T
        elif i == 0:
            m = h.mean(1, keepdims=True)
            v = ((h - m) ** 2).mean(1, keepdims=True)
            h = (h - m) / np.sqrt(v + 1e-5) * p(pre + "layer_norm.weight")[:, None] + p(pre + "layer_norm.bias")[:, None]
        h = gelu(h)
    h = h.T  # (T, C)
    if cfg["_proj_ln"]:
        h = layer_norm(h, p("feature_projection.layer_norm.weight"), p("feature_projection.layer_norm.bias"))
    h = h @ p("feature_projection.projection.weight").T + p("feature_projection.projection.bias")
    g, v = p("encoder.pos_conv_embed.conv.weight_g"), p("encoder.pos_conv_embed.conv.weight_v")
    w = g * v / np.sqrt((v ** 2).sum(axis=(0, 1), keepdims=True))
    k = cfg["num_conv_pos_embeddings"]
    pos = conv1d(h.T, w, p("encoder.pos_conv_embed.conv.bias"), pad=k // 2, groups=cfg["num_conv_pos_embedding_groups"])
    if k % 2 == 0:
        pos = pos[:, :-1]
    h = h + gelu(pos).T
    stable = cfg["do_stable_layer_norm"]
    if not stable:
        h = layer_norm(h, p("encoder.layer_norm.weight"), p("encoder.layer_norm.bias"))
    states = [h]
    nh = cfg["num_attention_heads"]
    d = h.shape[1]
    hd = d // nh
    for i in range(cfg["num_hidden_layers"]):
        pre = f"encoder.layers.{i}."
        lin = lambda x, n: x @ p(pre + n + ".weight").T + p(pre + n + ".bias")
        res = h
        if stable:
            h = layer_norm(h, p(pre + "layer_norm.weight"), p(pre + "layer_norm.bias"))
        q = lin(h, "attention.q_proj") * hd ** -0.5
        kk = lin(h, "attention.k_proj")
        vv = lin(h, "attention.v_proj")
        t = h.shape[0]
        q, kk, vv = [a.reshape(t, nh, hd).transpose(1, 0, 2) for a in (q, kk, vv)]
        att = q @ kk.transpose(0, 2, 1)
        att = np.exp(att - att.max(-1, keepdims=True))
        att /= att.sum(-1, keepdims=True)
        o = (att @ vv).transpose(1, 0, 2).reshape(t, d)
        h = res + lin(o, "attention.out_proj")
        if stable:
            f = layer_norm(h, p(pre + "final_layer_norm.weight"), p(pre + "final_layer_norm.bias"))
            h = h + lin(gelu(lin(f, "feed_forward.intermediate_dense")), "feed_forward.output_dense")
        else:
            h = layer_norm(h, p(pre + "layer_norm.weight"), p(pre + "layer_norm.bias"))
            h = h + lin(gelu(lin(h, "feed_forward.intermediate_dense")), "feed_forward.output_dense")
            h = layer_norm(h, p(pre + "final_layer_norm.weight"), p(pre + "final_layer_norm.bias"))
        states.append(h)
    if stable:
        h = layer_norm(h, p("encoder.layer_norm.weight"), p("encoder.layer_norm.bias"))
        states[-1] = h
    return h, states


def make(name, model_type, stable, seed, prefix="", parametrized=False, normalize=False, proj_ln=True):
    rng = np.random.default_rng(seed)
    cfg = {
        "model_type": model_type, "architectures": ["HubertModel" if model_type == "hubert" else "Wav2Vec2Model"],
        "conv_dim": [8, 8, 8], "conv_kernel": [10, 3, 2], "conv_stride": [5, 2, 2], "conv_bias": stable,
        "feat_extract_norm": "layer" if stable else "group", "do_stable_layer_norm": stable,
        "hidden_size": 16, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 32,
        "hidden_act": "gelu", "layer_norm_eps": 1e-5, "num_conv_pos_embeddings": 4,
        "num_conv_pos_embedding_groups": 2,
    }
    if model_type == "hubert":
        cfg["feat_proj_layer_norm"] = proj_ln
    W = {}
    r = lambda *s: (rng.standard_normal(s) * 0.3).astype(np.float32)
    cin = 1
    for i, (c, k) in enumerate(zip(cfg["conv_dim"], cfg["conv_kernel"])):
        pre = f"feature_extractor.conv_layers.{i}."
        W[pre + "conv.weight"] = r(c, cin, k)
        if cfg["conv_bias"]:
            W[pre + "conv.bias"] = r(c)
        if stable or i == 0:
            W[pre + "layer_norm.weight"] = (1 + r(c)).astype(np.float32)
            W[pre + "layer_norm.bias"] = r(c)
        cin = c
    d, ff = cfg["hidden_size"], cfg["intermediate_size"]
    if proj_ln:
        W["feature_projection.layer_norm.weight"] = (1 + r(cin)).astype(np.float32)
        W["feature_projection.layer_norm.bias"] = r(cin)
    W["feature_projection.projection.weight"] = r(d, cin)
    W["feature_projection.projection.bias"] = r(d)
    W["encoder.pos_conv_embed.conv.weight_g"] = (np.abs(r(1, 1, 4)) + 0.5).astype(np.float32)
    W["encoder.pos_conv_embed.conv.weight_v"] = r(d, d // 2, 4)
    W["encoder.pos_conv_embed.conv.bias"] = r(d)
    W["encoder.layer_norm.weight"] = (1 + r(d)).astype(np.float32)
    W["encoder.layer_norm.bias"] = r(d)
    for i in range(cfg["num_hidden_layers"]):
        pre = f"encoder.layers.{i}."
        for n in ["q_proj", "k_proj", "v_proj", "out_proj"]:
            W[pre + f"attention.{n}.weight"] = r(d, d)
            W[pre + f"attention.{n}.bias"] = r(d)
        W[pre + "layer_norm.weight"] = (1 + r(d)).astype(np.float32)
        W[pre + "layer_norm.bias"] = r(d)
        W[pre + "feed_forward.intermediate_dense.weight"] = r(ff, d)
        W[pre + "feed_forward.intermediate_dense.bias"] = r(ff)
        W[pre + "feed_forward.output_dense.weight"] = r(d, ff)
        W[pre + "feed_forward.output_dense.bias"] = r(d)
        W[pre + "final_layer_norm.weight"] = (1 + r(d)).astype(np.float32)
        W[pre + "final_layer_norm.bias"] = r(d)
    t = np.arange(1600) / 16000
    audio = (0.5 * np.sin(2 * np.pi * 220 * t) * np.sin(2 * np.pi * 3 * t) + 0.05 * rng.standard_normal(len(t)) + 0.1).astype(np.float32)
    full = dict(cfg, _normalize=normalize, _proj_ln=(proj_ln if model_type == "hubert" else True))
    last, states = forward(full, W, audio)
    saved = {}
    for k, v in W.items():
        if parametrized and k.endswith("weight_g"):
            k = k.replace("weight_g", "parametrizations.weight.original0")
        elif parametrized and k.endswith("weight_v"):
            k = k.replace("weight_v", "parametrizations.weight.original1")
        saved[prefix + k] = v
    if prefix:
        saved[prefix + "masked_spec_embed"] = r(d)  # an extra tensor the encoder does not use
    d_out = os.path.join(OUT, name)
    os.makedirs(d_out, exist_ok=True)
    save_file(saved, os.path.join(d_out, "model.safetensors"))
    with open(os.path.join(d_out, "config.json"), "w") as f:
        json.dump(cfg, f, indent=1)
    with open(os.path.join(d_out, "preprocessor_config.json"), "w") as f:
        json.dump({"do_normalize": normalize, "feature_size": 1, "sampling_rate": 16000,
                   "return_attention_mask": stable, "padding_value": 0.0}, f, indent=1)
    with open(os.path.join(d_out, "reference.json"), "w") as f:
        json.dump({"audio": [float(v) for v in audio], "frames": int(last.shape[0]), "dim": int(last.shape[1]),
                   "last_hidden_state": [round(float(v), 7) for v in last.reshape(-1)],
                   "hidden_states": [[round(float(v), 7) for v in s.reshape(-1)] for s in states]}, f)
    print(name, last.shape, len(states))


if __name__ == "__main__":
    make("hubert_tiny", "hubert", stable=False, seed=1)
    make("wav2vec2_large_tiny", "wav2vec2", stable=True, seed=2, prefix="wav2vec2.", parametrized=True, normalize=True)
