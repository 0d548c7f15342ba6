"""Reference token ids for crates/text's CLIP tokenizer, from OpenAI CLIP's own algorithm
(simple_tokenizer.py: ftfy + html unescape, whitespace clean, lower case, the regex split,
byte-level BPE over bpe_simple_vocab_16e6.txt.gz).

    pip install ftfy regex
    python3 tools/text_reference.py     # rewrites crates/text/tests/fixtures/clip_tokens.json

The vocabulary file (MIT, from OpenAI CLIP via the open_clip_torch wheel) is committed beside
the fixtures.
"""
import gzip
import html
import json
import os

import ftfy
import regex as re

FIX = os.path.join(os.path.dirname(__file__), "..", "crates", "text", "tests", "fixtures")


def bytes_to_unicode():
    bs = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1)) + list(range(ord("®"), ord("ÿ") + 1))
    cs = bs[:]
    n = 0
    for b in range(2 ** 8):
        if b not in bs:
            bs.append(b)
            cs.append(2 ** 8 + n)
            n += 1
    return dict(zip(bs, [chr(c) for c in cs]))


class Tokenizer:
    def __init__(self, path, n_merges=49152 - 256 - 2):
        self.byte_encoder = bytes_to_unicode()
        merges = gzip.open(path).read().decode("utf-8").split("\n")[1:n_merges + 1]
        merges = [tuple(m.split()) for m in merges]
        self.merges = merges
        vocab = list(self.byte_encoder.values())
        vocab = vocab + [v + "</w>" for v in vocab]
        vocab += ["".join(m) for m in merges]
        vocab += ["<|startoftext|>", "<|endoftext|>"]
        self.encoder = {v: i for i, v in enumerate(vocab)}
        self.ranks = {m: i for i, m in enumerate(merges)}
        self.pat = re.compile(r"""<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+""", re.IGNORECASE)

    def bpe(self, token):
        word = tuple(token[:-1]) + (token[-1] + "</w>",)
        while len(word) > 1:
            pairs = {(word[i], word[i + 1]) for i in range(len(word) - 1)}
            best = min(pairs, key=lambda p: self.ranks.get(p, float("inf")))
            if best not in self.ranks:
                break
            out, i = [], 0
            while i < len(word):
                if i < len(word) - 1 and (word[i], word[i + 1]) == best:
                    out.append(word[i] + word[i + 1])
                    i += 2
                else:
                    out.append(word[i])
                    i += 1
            word = tuple(out)
        return word

    def encode(self, text):
        text = " ".join(html.unescape(html.unescape(ftfy.fix_text(text))).strip().split()).strip().lower()
        ids = []
        for tok in re.findall(self.pat, text):
            tok = "".join(self.byte_encoder[b] for b in tok.encode("utf-8"))
            ids.extend(self.encoder[t] for t in self.bpe(tok))
        return ids


SENTENCES = [
    "A woman feels furious.",
    "An impassive man.",
    "A man is in agony!",
    "  Extra   spaces\tand\nnewlines  ",
    "CAPITALS and MiXeD case, with commas; colons: and (brackets).",
    "Digits 2024 and 3.14159 and 1,000,000.",
    "Non-ASCII: café, naïve, Zürich, São Paulo, 東京, Москва.",
    "It's, we're, they've, I'm, you'll, he'd.",
    "Curly “quotes” and ‘apostrophes’ — and an em dash…",
    "Emoji 😀 and symbols © ® ™ &amp; &lt;html&gt;",
]


def main():
    tok = Tokenizer(os.path.join(FIX, "bpe_simple_vocab_16e6.txt.gz"))
    cases = [{"text": s, "ids": tok.encode(s)} for s in SENTENCES]
    with open(os.path.join(FIX, "clip_tokens.json"), "w") as fh:
        json.dump({"sot": tok.encoder["<|startoftext|>"], "eot": tok.encoder["<|endoftext|>"], "cases": cases}, fh, ensure_ascii=False, indent=1)
    # A small vocabulary in Hugging Face's layout (vocab.json + merges.txt): the byte-level
    # base, the first 3000 merges, and the special tokens.
    small = Tokenizer(os.path.join(FIX, "bpe_simple_vocab_16e6.txt.gz"), n_merges=3000)
    hf = os.path.join(FIX, "clip_hf_small")
    os.makedirs(hf, exist_ok=True)
    with open(os.path.join(hf, "vocab.json"), "w") as fh:
        json.dump(small.encoder, fh, ensure_ascii=False)
    with open(os.path.join(hf, "merges.txt"), "w") as fh:
        fh.write("#version: 0.2\n" + "\n".join(" ".join(m) for m in small.merges) + "\n")
    with open(os.path.join(hf, "tokens.json"), "w") as fh:
        json.dump([{"text": s, "ids": small.encode(s)} for s in SENTENCES], fh, ensure_ascii=False)
    print("wrote", len(cases), "cases")


if __name__ == "__main__":
    main()
