"""Reference outputs for crates/text's MiniLM (all-MiniLM-L6-v2) encoder: token ids from
Hugging Face `tokenizers` on the model's own tokenizer.json, and sentence embeddings from an
independent NumPy BERT (post-LN, exact GELU, mean pooling over the attention mask, L2 norm).

    pip install tokenizers numpy
    python3 tools/minilm_reference.py DIR   # DIR: the model folder (tools/setup.sh fetches it)
    # rewrites crates/text/tests/fixtures/minilm_expected.json
"""
import json
import math
import os
import struct
import sys

import numpy as np
from tokenizers import Tokenizer

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "text", "tests", "fixtures", "minilm_expected.json")
SENTENCES = [
    "A woman feels furious.",
    "An impassive man.",
    "A man is in agony!",
    "  Extra   spaces\tand CAPITALS, digits 2024 and 3.14.",
    "Non-ASCII: café, naïve, Zürich, 東京, Москва — “quoted”.",
    "unaffable misunderstanding antidisestablishmentarianism",
]


def load_safetensors(path):
    with open(path, "rb") as fh:
        n = struct.unpack("<Q", fh.read(8))[0]
        header = json.loads(fh.read(n))
        data = fh.read()
    out = {}
    for k, v in header.items():
        if k == "__metadata__":
            continue
        a, b = v["data_offsets"]
        dt = {"F32": np.float32, "F16": np.float16, "I64": np.int64}[v["dtype"]]
        out[k] = np.frombuffer(data[a:b], dtype=dt).reshape(v["shape"]).astype(np.float64)
    return out


def ln(x, w, b, eps=1e-12):
    m = x.mean(-1, keepdims=True)
    v = x.var(-1, keepdims=True)
    return (x - m) / np.sqrt(v + eps) * w + b


def gelu(x):
    return 0.5 * x * (1 + np.vectorize(math.erf)(x / math.sqrt(2)))


def embed(p, ids, cfg):
    T = len(ids)
    h, d = cfg["num_attention_heads"], cfg["hidden_size"]
    x = p["embeddings.word_embeddings.weight"][ids] + p["embeddings.position_embeddings.weight"][:T] \
        + p["embeddings.token_type_embeddings.weight"][0]
    x = ln(x, p["embeddings.LayerNorm.weight"], p["embeddings.LayerNorm.bias"])
    for i in range(cfg["num_hidden_layers"]):
        k = f"encoder.layer.{i}."
        lin = lambda x, n: x @ p[k + n + ".weight"].T + p[k + n + ".bias"]
        q = lin(x, "attention.self.query").reshape(T, h, d // h).transpose(1, 0, 2)
        kk = lin(x, "attention.self.key").reshape(T, h, d // h).transpose(1, 0, 2)
        v = lin(x, "attention.self.value").reshape(T, h, d // h).transpose(1, 0, 2)
        s = q @ kk.transpose(0, 2, 1) / math.sqrt(d // h)
        s = np.exp(s - s.max(-1, keepdims=True))
        s /= s.sum(-1, keepdims=True)
        a = (s @ v).transpose(1, 0, 2).reshape(T, d)
        x = ln(x + lin(a, "attention.output.dense"), p[k + "attention.output.LayerNorm.weight"], p[k + "attention.output.LayerNorm.bias"])
        y = gelu(lin(x, "intermediate.dense"))
        x = ln(x + lin(y, "output.dense"), p[k + "output.LayerNorm.weight"], p[k + "output.LayerNorm.bias"])
    e = x.mean(0)
    return e / np.linalg.norm(e)


def main():
    d = sys.argv[1]
    cfg = json.load(open(os.path.join(d, "config.json")))
    p = load_safetensors(os.path.join(d, "model.safetensors"))
    p = {k[len("bert."):] if k.startswith("bert.") else k: v for k, v in p.items()}
    tok = Tokenizer.from_file(os.path.join(d, "tokenizer.json"))
    tok.no_padding()
    cases = []
    for s in SENTENCES:
        ids = tok.encode(s).ids
        cases.append({"text": s, "ids": ids, "embedding": embed(p, ids, cfg).astype(np.float32).astype(float).tolist()})
    with open(OUT, "w") as fh:
        json.dump({"cases": cases}, fh, ensure_ascii=False)
    print("wrote", len(cases), "cases")


if __name__ == "__main__":
    main()
