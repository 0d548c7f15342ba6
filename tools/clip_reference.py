"""Independent NumPy implementation of the CLIP text tower (Hugging Face CLIPTextModel +
text_projection: pre-LN, causal attention, QuickGELU, pooling at the end-of-text token) and the
writer of a tiny random CLIP model in Hugging Face layout for crates/text's tests.

    python3 tools/clip_reference.py     # rewrites crates/text/tests/fixtures/clip_tiny/
"""
import json
import os
import struct

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "text", "tests", "fixtures", "clip_tiny")
CFG = dict(vocab_size=3514, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
           num_attention_heads=4, max_position_embeddings=77, layer_norm_eps=1e-5,
           hidden_act="quick_gelu", projection_dim=16)


def write_safetensors(path, tensors):
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name], dtype=np.float32)
        b = a.tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        blobs.append(b)
        offset += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def ln(x, w, b, eps):
    m = x.mean(-1, keepdims=True)
    v = x.var(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * w + b


def forward(p, ids, c):
    d, h = c["hidden_size"], c["num_attention_heads"]
    T = ids.shape[1]
    x = p["text_model.embeddings.token_embedding.weight"][ids] + p["text_model.embeddings.position_embedding.weight"][:T]
    mask = np.triu(np.full((T, T), -np.inf), 1)
    for i in range(c["num_hidden_layers"]):
        k = f"text_model.encoder.layers.{i}."
        lin = lambda x, n: x @ p[k + n + ".weight"].T + p[k + n + ".bias"]
        r = x
        y = ln(x, p[k + "layer_norm1.weight"], p[k + "layer_norm1.bias"], c["layer_norm_eps"])
        B = y.shape[0]
        q = lin(y, "self_attn.q_proj").reshape(B, T, h, d // h).transpose(0, 2, 1, 3) * (d // h) ** -0.5
        kk = lin(y, "self_attn.k_proj").reshape(B, T, h, d // h).transpose(0, 2, 1, 3)
        v = lin(y, "self_attn.v_proj").reshape(B, T, h, d // h).transpose(0, 2, 1, 3)
        s = q @ kk.transpose(0, 1, 3, 2) + mask
        s = np.exp(s - s.max(-1, keepdims=True))
        s /= s.sum(-1, keepdims=True)
        a = (s @ v).transpose(0, 2, 1, 3).reshape(B, T, d)
        x = r + lin(a, "self_attn.out_proj")
        r = x
        y = ln(x, p[k + "layer_norm2.weight"], p[k + "layer_norm2.bias"], c["layer_norm_eps"])
        y = lin(y, "mlp.fc1")
        y = y / (1 + np.exp(-1.702 * y))
        x = r + lin(y, "mlp.fc2")
    x = ln(x, p["text_model.final_layer_norm.weight"], p["text_model.final_layer_norm.bias"], c["layer_norm_eps"])
    pooled = x[np.arange(x.shape[0]), ids.argmax(-1)]
    return pooled @ p["text_projection.weight"].T


def main():
    rng = np.random.default_rng(5)
    c = CFG
    d, f, V = c["hidden_size"], c["intermediate_size"], c["vocab_size"]
    p = {
        "text_model.embeddings.token_embedding.weight": rng.normal(0, 0.5, (V, d)),
        "text_model.embeddings.position_embedding.weight": rng.normal(0, 0.1, (77, d)),
        "text_model.final_layer_norm.weight": rng.uniform(0.5, 1.5, d),
        "text_model.final_layer_norm.bias": rng.normal(0, 0.1, d),
        "text_projection.weight": rng.normal(0, 0.3, (c["projection_dim"], d)),
        # A vision tensor the text tower must ignore, as in a full CLIPModel checkpoint.
        "vision_model.post_layernorm.weight": np.ones(8),
        "logit_scale": np.array(2.6592),
    }
    for i in range(c["num_hidden_layers"]):
        k = f"text_model.encoder.layers.{i}."
        for n, shape in [("self_attn.q_proj", (d, d)), ("self_attn.k_proj", (d, d)), ("self_attn.v_proj", (d, d)),
                         ("self_attn.out_proj", (d, d)), ("mlp.fc1", (f, d)), ("mlp.fc2", (d, f))]:
            p[k + n + ".weight"] = rng.normal(0, 0.3, shape)
            p[k + n + ".bias"] = rng.normal(0, 0.05, shape[0])
        for n in ["layer_norm1", "layer_norm2"]:
            p[k + n + ".weight"] = rng.uniform(0.5, 1.5, d)
            p[k + n + ".bias"] = rng.normal(0, 0.1, d)
    p = {k: v.astype(np.float32) for k, v in p.items()}
    os.makedirs(OUT, exist_ok=True)
    write_safetensors(os.path.join(OUT, "model.safetensors"), p)
    with open(os.path.join(OUT, "config.json"), "w") as fh:
        json.dump({"architectures": ["CLIPModel"], "projection_dim": c["projection_dim"],
                   "text_config": {k: v for k, v in c.items() if k != "projection_dim"}}, fh, indent=1)
    # Token rows: [sot, ..., eot, 0 ...] with ids inside the tiny vocabulary.
    sot, eot = V - 2, V - 1
    rows = []
    for n in (3, 7, 1):
        ids = [sot] + rng.integers(0, V - 2, n).tolist() + [eot]
        rows.append(ids + [0] * (77 - len(ids)))
    ids = np.array(rows)
    emb = forward({k: v.astype(np.float64) for k, v in p.items()}, ids, c)
    with open(os.path.join(OUT, "expected.json"), "w") as fh:
        json.dump({"ids": rows, "embeddings": emb.astype(np.float32).astype(float).tolist()}, fh)
    # The same weights in OpenCLIP's layout (fused qkv, raw projection matrix) …
    oc = {"token_embedding.weight": p["text_model.embeddings.token_embedding.weight"],
          "positional_embedding": p["text_model.embeddings.position_embedding.weight"],
          "ln_final.weight": p["text_model.final_layer_norm.weight"], "ln_final.bias": p["text_model.final_layer_norm.bias"],
          "text_projection": p["text_projection.weight"].T.copy(), "logit_scale": p["logit_scale"]}
    for i in range(c["num_hidden_layers"]):
        k, o = f"text_model.encoder.layers.{i}.", f"transformer.resblocks.{i}."
        oc[o + "attn.in_proj_weight"] = np.concatenate([p[k + f"self_attn.{n}_proj.weight"] for n in "qkv"])
        oc[o + "attn.in_proj_bias"] = np.concatenate([p[k + f"self_attn.{n}_proj.bias"] for n in "qkv"])
        for a, b in [("attn.out_proj", "self_attn.out_proj"), ("mlp.c_fc", "mlp.fc1"), ("mlp.c_proj", "mlp.fc2"),
                     ("ln_1", "layer_norm1"), ("ln_2", "layer_norm2")]:
            oc[o + a + ".weight"] = p[k + b + ".weight"]
            oc[o + a + ".bias"] = p[k + b + ".bias"]
    ocdir = os.path.join(OUT, "..", "clip_tiny_openclip")
    os.makedirs(ocdir, exist_ok=True)
    write_safetensors(os.path.join(ocdir, "open_clip_model.safetensors"), oc)
    with open(os.path.join(ocdir, "open_clip_config.json"), "w") as fh:
        json.dump({"model_cfg": {"embed_dim": c["projection_dim"], "text_cfg": {
            "context_length": 77, "vocab_size": V, "width": d, "heads": c["num_attention_heads"],
            "layers": c["num_hidden_layers"], "mlp_ratio": f / d}}}, fh, indent=1)
    # … and a tokenizer.json (Hugging Face `tokenizers` BPE) for the tiny vocabulary.
    small = json.load(open(os.path.join(OUT, "..", "clip_hf_small", "vocab.json")))
    merges = [l for l in open(os.path.join(OUT, "..", "clip_hf_small", "merges.txt")).read().split("\n")[1:] if l]
    with open(os.path.join(ocdir, "tokenizer.json"), "w") as fh:
        json.dump({"version": "1.0", "model": {"type": "BPE", "vocab": small, "merges": merges,
                   "end_of_word_suffix": "</w>", "unk_token": "<|endoftext|>"}}, fh, ensure_ascii=False)

    # The tokenizer of the same tiny vocabulary (written by tools/text_reference.py).
    import shutil
    for name in ("vocab.json", "merges.txt"):
        shutil.copy(os.path.join(OUT, "..", "clip_hf_small", name), os.path.join(OUT, name))
    print("wrote", sorted(os.listdir(OUT)))


if __name__ == "__main__":
    main()
