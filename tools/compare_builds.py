#!/usr/bin/env python3
"""Two builds of `infer_timing` (crates/vqvae2/examples) timed in interleaved rounds, so that a
noisy minute hits both: a refactor's or an optimisation's speed against the build before it.

  cargo build --release -p vqvae2 --example infer_timing   # in each checkout
  python3 tools/compare_builds.py OLD/examples/infer_timing NEW/examples/infer_timing [ROUNDS]

Prints, per path (stage-1 forward at B = 1, T = 256; stage-2 generation of 10 s), the median
over the rounds of each round's median call, and new/old. Run it alone on the machine.
"""
import json
import statistics
import subprocess
import sys


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    rounds = int(sys.argv[3]) if len(sys.argv) == 4 else 12
    bins = {"old": sys.argv[1], "new": sys.argv[2]}
    procs = {k: subprocess.Popen([v], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for k, v in bins.items()}
    res = {k: {"forward": [], "generate": []} for k in bins}

    def ask(k, cmd):
        p = procs[k]
        p.stdin.write(cmd + "\n")
        p.stdin.flush()
        line = p.stdout.readline()
        if not line:
            sys.exit(f"{bins[k]}: ended without an answer to {cmd!r}")
        return json.loads(line)

    for k in bins:  # warm-up
        ask(k, "forward 3")
        ask(k, "generate 2")
    for r in range(rounds):
        for k in (["old", "new"] if r % 2 == 0 else ["new", "old"]):
            res[k]["forward"].append(statistics.median(ask(k, "forward 5")))
            res[k]["generate"].append(statistics.median(ask(k, "generate 3")))
    for k in bins:
        procs[k].stdin.write("quit\n")
        procs[k].stdin.flush()
    for what in ["forward", "generate"]:
        o, n = statistics.median(res["old"][what]), statistics.median(res["new"][what])
        print(f"{what}: old {o * 1e3:.2f} ms, new {n * 1e3:.2f} ms, new/old {n / o:.3f} "
              f"(medians of {rounds} interleaved rounds)")


if __name__ == "__main__":
    main()
