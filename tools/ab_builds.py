#!/usr/bin/env python3
"""Two builds of `infer_timing` taking turns: the B = 1 forward and the 10 s generation.

    python3 tools/ab_builds.py NEW_BINARY OLD_BINARY [ROUNDS]

e.g. a `-C target-cpu=native` build against the default one (README, "A build for this CPU
only"): `~/.cache/vqface/target-native/release/examples/infer_timing` and
`~/.cache/vqface/target/release/examples/infer_timing`, each built with `cargo build --release
--workspace --example infer_timing`. Each round times 10 calls of one path in one process,
then in the other (the order flips every round), so both see the same minute of a shared
machine; a round's ratio is NEW's median over OLD's. One warm-up call batch is not counted.
Prints each path's medians and the ratio's median [min, max] over the rounds.
"""
import json
import statistics
import subprocess
import sys


def start(binary):
    return subprocess.Popen([binary], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def call(proc, path, n):
    """`infer_timing`'s protocol: `PATH N` → a JSON list of N wall times in seconds."""
    proc.stdin.write(f"{path} {n}\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 12
    procs = {"new": start(sys.argv[1]), "old": start(sys.argv[2])}
    paths = ["forward", "generate"]
    for p in procs.values():
        for path in paths:
            call(p, path, 5)
    medians = {k: {path: [] for path in paths} for k in procs}
    ratios = {path: [] for path in paths}
    for r in range(rounds):
        for path in paths:
            order = ["new", "old"] if r % 2 == 0 else ["old", "new"]
            m = {}
            for k in order:
                m[k] = statistics.median(call(procs[k], path, 10))
                medians[k][path].append(m[k])
            ratios[path].append(m["new"] / m["old"])
    for path in paths:
        print("%-8s new %.2f ms  old %.2f ms  ratio median %.3f [%.3f, %.3f] over %d rounds" % (
            path,
            statistics.median(medians["new"][path]) * 1e3,
            statistics.median(medians["old"][path]) * 1e3,
            statistics.median(ratios[path]), min(ratios[path]), max(ratios[path]), rounds))
    for p in procs.values():
        p.stdin.write("quit\n")
        p.stdin.flush()
        p.wait()


if __name__ == "__main__":
    main()
