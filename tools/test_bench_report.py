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


def flops(root, path, n):
    d = os.path.join(root, path)
    os.makedirs(d, exist_ok=True)
    json.dump({"flops": n}, open(os.path.join(d, "flops.json"), "w"))


def report(root, now):
    """bench_report.py over `root` as the sitting that began a minute before `now`: its
    output and the JSON it wrote."""
    out = os.path.join(root, "out.json")
    r = subprocess.run(
        [sys.executable, os.path.join(HERE, "bench_report.py"), root, "", out, str(int(now - 60))],
        capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r, json.load(open(out))


def main():
    with tempfile.TemporaryDirectory() as root:
        now = time.time()
        # An earlier sitting's stage-2 figure, and this sitting's stage-1 forward.
        estimate(root, "stage2_paper/generate_10s_one_window", 35e6, now - 3600)
        estimate(root, "stage1_paper/forward_b1_t256", 29e6, now)
        r, doc = report(root, now)
        assert abs(doc["stage1_forward_b1_t256_s"] - 0.029) < 1e-12, doc
        assert doc["stage2_generate_10s_s"] is None, "an earlier sitting's figure was reported: %s" % doc
        line = next(l for l in r.stdout.splitlines() if l.startswith("stage-2 generation"))
        assert "0.035" not in line, line
        # No probe in this sitting: no peak share, and the figures that need none still given.
        assert doc["gemm_2048_gflops"] is None, doc
        assert "stage1_forward_b1_t256_peak_share" not in doc, doc
    with tempfile.TemporaryDirectory() as root:
        now = time.time()
        # The roofline: 2.6 GFLOP in 29 ms is 89.7 GFLOP/s; the probe 17.2 GFLOP in 0.143 s
        # is 120.1 GFLOP/s, so the share is 0.747; the lookup's FLOPs come from its file too.
        estimate(root, "stage1_paper/forward_b1_t256", 29e6, now)
        flops(root, "stage1_paper/forward_b1_t256", 2.6e9)
        estimate(root, "gemm_probe/matmul_2048", 0.143e9, now)
        flops(root, "gemm_probe/matmul_2048", 2 * 2048 ** 3)
        estimate(root, "codebook_lookup/matmul_k256/16384", 20e6, now)
        flops(root, "codebook_lookup/matmul_k256/16384", 2 * 16384 * 256 * 256)
        r, doc = report(root, now)
        peak = 2 * 2048 ** 3 / 0.143 / 1e9
        assert abs(doc["gemm_2048_gflops"] - peak) < 1e-9, doc
        assert abs(doc["stage1_forward_b1_t256_gflops"] - 2.6 / 0.029) < 1e-9, doc
        assert abs(doc["stage1_forward_b1_t256_peak_share"] - 2.6 / 0.029 / peak) < 1e-12, doc
        lookup = 2 * 16384 * 256 * 256 / 0.020 / 1e9
        assert abs(doc["codebook_lookup_peak_share"] - lookup / peak) < 1e-12, doc
        assert "stage2_generate_10s_gflops" not in doc, doc
        row = next(l for l in r.stdout.splitlines() if l.startswith("stage1_forward_b1_t256"))
        assert "75%" in row and "met" in row, row
    print("bench_report: only this sitting's benches are reported")


if __name__ == "__main__":
    main()
