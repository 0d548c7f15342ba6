#!/usr/bin/env python3
"""tools/bench_report.py reports only the benches of this sitting (run by tools/test.sh).

`tools/bench.sh --only …` runs some of the benches; criterion keeps the estimates of every
earlier run in the same folder, and the report once printed those as "this run"'s figures.
"""
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def estimate(root, path, median_ns, mtime):
    d = os.path.join(root, path, "new")
    os.makedirs(d)
    f = os.path.join(d, "estimates.json")
    json.dump({"median": {"point_estimate": median_ns}}, open(f, "w"))
    os.utime(f, (mtime, mtime))


def main():
    with tempfile.TemporaryDirectory() as root:
        now = time.time()
        # An earlier sitting's stage-2 figure, and this sitting's stage-1 forward.
        estimate(root, "stage2_paper/generate_10s_one_window", 35e6, now - 3600)
        estimate(root, "stage1_paper/forward_b1_t256", 29e6, now)
        out = os.path.join(root, "out.json")
        r = subprocess.run(
            [sys.executable, os.path.join(HERE, "bench_report.py"), root, "", out, str(int(now - 60))],
            capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        doc = json.load(open(out))
        assert abs(doc["stage1_forward_b1_t256_s"] - 0.029) < 1e-12, doc
        assert doc["stage2_generate_10s_s"] is None, "an earlier sitting's figure was reported: %s" % doc
        line = next(l for l in r.stdout.splitlines() if l.startswith("stage-2 generation"))
        assert "0.035" not in line, line
    print("bench_report: only this sitting's benches are reported")


if __name__ == "__main__":
    main()
