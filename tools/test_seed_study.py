#!/usr/bin/env python3
"""tools/seed_study.py against hand-computed spreads on two made-up runs (run by tools/test.sh)."""
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def run(root, name, seed, mve, lve, s1, jaw, swaps, silence, variant=None):
    d = os.path.join(root, name)
    os.makedirs(d)
    w = lambda f, v: json.dump(v, open(os.path.join(d, f), "w"))
    label = {None: "full", "no-qtop": "without Q_top"}[variant]
    w("table1.json", [
        {"model": "paper, full", "mve": 1.0, "lve": 1.0, "diversity": 1.0},
        {"model": "vqface, full, unseen voice", "mve": 9.0, "lve": 9.0, "diversity": 5e-5},
        {"model": f"vqface, {label}", "mve": mve, "lve": lve, "diversity": 5e-5},
        {"model": "stage-1 reconstruction", "mve": 1.0, "lve": s1, "diversity": None},
        {"model": "mean face", "mve": 8e-4, "lve": 4e-5, "diversity": None},
    ])
    w("lip_sync.json", {"sync": [
        {"part": "test", "source": "stage-1 reconstruction", "jaw_correlation": 0.9, "jaw_amplitude": 0.9},
        {"part": "test", "source": "vqface sample 0", "jaw_correlation": jaw, "jaw_amplitude": 0.9},
        {"part": "unseen", "source": "vqface sample 0", "jaw_correlation": 0.1, "jaw_amplitude": 0.1},
    ], "codes": []})
    w("controllability.json", {"emotion_swap_success": swaps, "emotion_own_sentence": 0.9,
                               "subject_swap_success": 1.0})
    w("silence.json", {"quiet": [{"jaw_std_ratio": silence}, {"jaw_std_ratio": silence / 2}]})
    cfg = {"train1": {"seed": seed}, "train2": {"seed": seed}}
    if variant:
        cfg["stage1"] = {"variant": variant}
    w("run.json", cfg)
    return d


def main():
    with tempfile.TemporaryDirectory() as root:
        a = run(root, "a", 42, 4.0e-4, 1.2e-5, 0.6e-5, 0.84, 0.86, 0.1)
        b = run(root, "b", 7, 4.4e-4, 1.0e-5, 0.8e-5, 0.78, 0.90, 0.2)
        out = os.path.join(root, "study")
        r = subprocess.run([sys.executable, os.path.join(HERE, "seed_study.py"), out, a, b],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        doc = json.load(open(out + ".json"))
        s = doc["summary"]
        # MVE ÷ mean face: 0.5 and 0.55; mean 0.525, worst (highest) 0.55: over 0.52.
        assert abs(s["mve"]["mean"] - 0.525) < 1e-12 and abs(s["mve"]["worst"] - 0.55) < 1e-12, s["mve"]
        assert s["mve"]["met"] is False
        # LVE: 0.3 and 0.25 (mean 0.275, worst 0.3: met); stage 1: 0.15 and 0.2 (met).
        assert abs(s["lve"]["worst"] - 0.3) < 1e-12 and s["lve"]["met"] is True, s["lve"]
        assert abs(s["stage1_lve"]["mean"] - 0.175) < 1e-12 and s["stage1_lve"]["met"], s["stage1_lve"]
        # Jaw: the test part's model row only; mean 0.81 < 0.83, worst (lowest) 0.78 < 0.80.
        assert abs(s["jaw_correlation"]["mean"] - 0.81) < 1e-12 and s["jaw_correlation"]["worst"] == 0.78
        assert s["jaw_correlation"]["met"] is False
        # Swaps: mean 0.88, worst 0.86: met; silence 0.1 and 0.2: worst 0.2 > 0.15.
        assert s["swaps"]["met"] is True and s["silence"]["met"] is False, (s["swaps"], s["silence"])
        assert [x["seeds"] for x in doc["runs"]] == [[42, 42], [7, 7]]
        md = open(out + ".md").read()
        assert "| **mean** |" in md and "model MVE ÷ mean face: mean ≤ 0.52, worst ≤ 0.52: MISSED" in md, md
        assert doc["machine"]["best_path"] in ("avx512", "avx2", "portable")
        # A Table 2 variant's runs are read from their own row (once a KeyError).
        c = run(root, "c", 11, 3.6e-4, 1.2e-5, 0.7e-5, 0.8, 0.7, 0.3, variant="no-qtop")
        r = subprocess.run([sys.executable, os.path.join(HERE, "seed_study.py"), out + "q", c],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        q = json.load(open(out + "q.json"))["summary"]
        assert abs(q["mve"]["mean"] - 0.45) < 1e-12, q["mve"]
        # A table without the run's row is refused by name.
        json.dump([{"model": "mean face", "mve": 1, "lve": 1}], open(os.path.join(c, "table1.json"), "w"))
        r = subprocess.run([sys.executable, os.path.join(HERE, "seed_study.py"), out + "q", c],
                           capture_output=True, text=True)
        assert r.returncode != 0 and "no row 'vqface, without Q_top'" in r.stderr, r.stderr
    print("seed_study: mean and worst against hand values, any variant")


if __name__ == "__main__":
    main()
