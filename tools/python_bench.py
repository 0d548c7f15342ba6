"""Model.generate from Python against the same library calls from Rust (issue 45's ≤ 5 % target).

Alternates ROUNDS batches of N calls: N from Python (the installed `vqface` wheel), then N from
`generate_timing` (crates/vqface/examples), so both see the same state of a shared machine.
Both decode the same file, parse the sentence, check and generate on a run loaded once.

usage: python tools/python_bench.py RUN AUDIO TIMING_BIN [--rounds R] [--n N] [--json OUT]
"""

import argparse
import json
import platform
import statistics
import subprocess
import time

import vqface


def cpu():
    """The CPU's model name and whether it has AVX-512 (figures name their CPU)."""
    try:
        info = open("/proc/cpuinfo").read()
    except OSError:
        return platform.machine()
    name = next((l.split(":", 1)[1].strip() for l in info.splitlines() if l.startswith("model name")), "")
    return f"{name}, {'AVX-512' if ' avx512f' in info else 'no AVX-512'}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("audio")
    ap.add_argument("timing_bin")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--samples", type=int, default=1)
    ap.add_argument("--text", default="A woman feels furious.")
    ap.add_argument("--json")
    a = ap.parse_args()
    model = vqface.Model.load(a.run)
    rust = subprocess.Popen(
        [a.timing_bin, a.run, a.audio, a.text, str(a.samples)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )

    def rust_batch(n):
        rust.stdin.write(f"generate {n}\n")
        rust.stdin.flush()
        return json.loads(rust.stdout.readline())

    def py_batch(n):
        times = []
        for _ in range(n):
            t = time.perf_counter()
            model.generate(a.audio, [a.text], samples=a.samples)
            times.append(time.perf_counter() - t)
        return times

    # One warm-up batch each (feature cache filled, allocator warm).
    py_batch(2), rust_batch(2)
    py, rs = [], []
    for r in range(a.rounds):
        py += py_batch(a.n)
        rs += rust_batch(a.n)
        print(f"round {r + 1}/{a.rounds}: python {statistics.median(py) * 1e3:.2f} ms, "
              f"rust {statistics.median(rs) * 1e3:.2f} ms (medians so far)", flush=True)
    rust.stdin.write("quit\n")
    rust.stdin.close()
    rust.wait()
    out = {
        "cpu": cpu(),
        "calls_each": len(py),
        "python_median_s": statistics.median(py),
        "rust_median_s": statistics.median(rs),
        "python_min_s": min(py),
        "rust_min_s": min(rs),
    }
    out["overhead_median"] = out["python_median_s"] / out["rust_median_s"] - 1
    out["overhead_min"] = out["python_min_s"] / out["rust_min_s"] - 1
    print(json.dumps(out, indent=2))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
