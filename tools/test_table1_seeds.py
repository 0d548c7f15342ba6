#!/usr/bin/env python3
"""tools/table1_seeds.py against hand values on a made-up table1.json (run by tools/test.sh)."""
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def row(model, part, seeds, mve, lve, spread=None):
    r = {"model": model, "key": {"part": part, "seeds": seeds}, "mve": mve, "lve": lve,
         "mee": None, "diversity": None}
    if spread:
        r["spread"] = {"seeds": spread}
    return r


def main():
    table = [
        {"model": "paper, full", "mve": 1.0, "lve": 1.0},
        row("mean face", "test", "Own", 8.0, 4.0),
        row("vqface, full", "test", "Own", 4.0, 1.0),
        row("vqface, full, stage-2 seed 7", "test", {"Stage2": 7}, 6.0, 2.0),
        row("vqface, full, mean of 2 stage-2 seeds", "test", {"MeanOf": 2}, 5.0, 1.5, [42, 7]),
        row("FaceFormer, vertex space", "test", "Own", 8.0, 4.0),
        row("FaceFormer, vertex space, seed 7", "test", {"Training": 7}, 8.0, 2.0),
        row("FaceFormer, vertex space, mean of 2 seeds", "test", {"MeanOf": 2}, 8.0, 3.0, [42, 7]),
        row("mean face, unseen voice", "unseen", "Own", 1.0, 1.0),
    ]
    with tempfile.TemporaryDirectory() as d:
        json.dump(table, open(os.path.join(d, "table1.json"), "w"))
        tool = os.path.join(HERE, "table1_seeds.py")
        r = subprocess.run([sys.executable, tool, d], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.splitlines()
        # vqface: MVE ÷ mean face 0.5 and 0.75 → 0.625 ± 0.177; LVE 0.25, 0.5 → 0.375 ± 0.177;
        # ordered by LVE ratio, before FaceFormer (0.75 ± 0.354).
        assert lines[2].startswith("| vqface, full | 42, 7 | 0.625 ± 0.177 | 0.375 ± 0.177 |"), lines[2]
        assert lines[3].startswith("| FaceFormer, vertex space | 42, 7 | 1.000 ± 0.000 | 0.750 ± 0.354 |"), lines[3]
        assert lines[4].startswith("| mean face |"), lines[4]
        # The unseen part has no mean rows: refused, naming what to run.
        r = subprocess.run([sys.executable, tool, d, "unseen"], capture_output=True, text=True)
        assert r.returncode != 0 and "--seeds N" in r.stderr, r.stderr
        # A seed row missing: refused by name.
        json.dump([t for t in table if "seed 7" not in t["model"] or "stage-2" in t["model"]],
                  open(os.path.join(d, "table1.json"), "w"))
        r = subprocess.run([sys.executable, tool, d], capture_output=True, text=True)
        assert r.returncode != 0 and "FaceFormer, vertex space: a seed's row is missing" in r.stderr, r.stderr
    print("table1_seeds.py: ok")


if __name__ == "__main__":
    main()
