#!/usr/bin/env python3
"""vqface's two inference paths and PyTorch's, interleaved batch by batch on one machine.

    .torchenv/bin/python tools/bench_interleaved.py [--rounds 8] [--calls 10] [--json OUT]

Why: `tools/bench.sh --torch` runs criterion and then the PyTorch reference script, minutes
apart; on a shared host the two B = 1 inference ratios moved by a third between such
sittings, because the host's load moved, not the code. Here the Rust side
(`crates/vqvae2/examples/infer_timing.rs`, the calls of `benches/stage1.rs` and
`benches/stage2.rs`) and PyTorch (the model of ../shared/bench/torch_reference.py, imported,
2 threads) take turns: each round times `--calls` calls of one path on one side, then on the
other (the order flips every round), so both see the same minute of the machine. A round's
ratio is vqface's median over PyTorch's; PyTorch's figure is the faster of its two forms
(with and without its transformer fast path), as `tools/bench_report.py` takes it. One
warm-up round is not counted.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "..", "shared", "bench"))

import torch  # noqa: E402
import torch_reference as ref  # noqa: E402


def torch_paths():
    """The reference's stage-1 inference (B = 1, T = 256) and stage-2 generation of 10 s."""
    torch.manual_seed(0)
    s1 = ref.Stage1().eval()
    face, s, t, _, _ = ref.inputs(1, 256)
    s2 = ref.Stage2(ref.Stage1()).eval()
    _, s_, t_, speech, _ = ref.inputs(1, 250)
    sp = ref.pad_to(speech, 16)

    def forward():
        with torch.no_grad():
            return s1(face, s, t)[0]

    def generate():
        with torch.no_grad():
            return s2.generate(sp, s_, t_, tau=ref.TAU)[0][:, :250]

    return {"forward": forward, "generate": generate}


def steal_jiffies():
    """The hypervisor's stolen time over all CPUs so far (/proc/stat), 0 where unknown."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) if fields[0] == "cpu" and len(fields) > 8 else 0
    except OSError:
        return 0


HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def time_torch(fn, calls):
    """Median seconds of `calls` calls, the faster of the fast path on and off."""
    best = None
    for fastpath in (True, False):
        torch.backends.mha.set_fastpath_enabled(fastpath)
        fn()
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        m = statistics.median(times)
        best = m if best is None else min(best, m)
    torch.backends.mha.set_fastpath_enabled(True)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--calls", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--binary", default=None,
                    help="infer_timing (default: $CARGO_TARGET_DIR/release/examples/infer_timing)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if args.rounds < 1 or args.calls < 1:
        sys.exit("bench_interleaved: --rounds and --calls must be at least 1")
    torch.set_num_threads(args.threads)
    target = os.environ.get("CARGO_TARGET_DIR",
                            os.path.join(os.path.expanduser("~"), ".cache", "vqface", "target"))
    binary = args.binary or os.path.join(target, "release", "examples", "infer_timing")
    if not os.path.isfile(binary):
        sys.exit(f"bench_interleaved: {binary} is missing; build it with "
                 "`cargo build --release --workspace --example infer_timing`")
    rust = subprocess.Popen([binary], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def time_rust(path, calls):
        rust.stdin.write(f"{path} {calls}\n")
        rust.stdin.flush()
        line = rust.stdout.readline()
        if not line:
            sys.exit(f"bench_interleaved: {binary} ended without an answer")
        times = json.loads(line)
        return statistics.median(times)

    paths = torch_paths()
    rounds = {p: [] for p in paths}
    for r in range(args.rounds + 1):
        for p, fn in paths.items():
            sides = [("vqface", lambda: time_rust(p, args.calls)),
                     ("torch", lambda: time_torch(fn, args.calls))]
            if r % 2:
                sides.reverse()
            got = {}
            for name, run in sides:
                time.sleep(0.2)  # let the other side's threads go idle
                s0, t0 = steal_jiffies(), time.monotonic()
                got[name] = run()
                # Share of the two CPUs' time the hypervisor gave to someone else meanwhile.
                got[name + "_steal"] = (steal_jiffies() - s0) / HZ / (
                    args.threads * max(time.monotonic() - t0, 1e-9))
            if r > 0:
                rounds[p].append(got)
                print(f"round {r} {p:8s} vqface {got['vqface'] * 1e3:7.2f} ms  torch "
                      f"{got['torch'] * 1e3:7.2f} ms  ratio {got['vqface'] / got['torch']:.3f}  "
                      f"stolen {got['vqface_steal']:.0%} / {got['torch_steal']:.0%}",
                      flush=True)
    rust.stdin.write("quit\n")
    rust.stdin.flush()
    rust.wait()
    summary = {}
    for p, rs in rounds.items():
        ratios = [x["vqface"] / x["torch"] for x in rs]
        summary[p] = {
            "vqface_median_s": statistics.median(x["vqface"] for x in rs),
            "torch_median_s": statistics.median(x["torch"] for x in rs),
            "ratio_median": statistics.median(ratios),
            "ratio_min": min(ratios),
            "ratio_max": max(ratios),
            "stolen_share_vqface": statistics.mean(x["vqface_steal"] for x in rs),
            "stolen_share_torch": statistics.mean(x["torch_steal"] for x in rs),
            "rounds": rs,
        }
    print("\npath (paper sizes)                 vqface     PyTorch   ratio: median [min, max] "
          f"over {args.rounds} rounds")
    names = {"forward": "stage-1 forward, B = 1, T = 256", "generate": "stage-2 generation, 10 s"}
    for p, s in summary.items():
        print(f"{names[p]:34s} {s['vqface_median_s'] * 1e3:7.2f} ms {s['torch_median_s'] * 1e3:7.2f} ms"
              f"   {s['ratio_median']:.3f} [{s['ratio_min']:.3f}, {s['ratio_max']:.3f}]"
              f"   CPU time stolen by the hypervisor: {s['stolen_share_vqface']:.0%} / "
              f"{s['stolen_share_torch']:.0%}")
    if args.json:
        out = {"when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "cpu": ref.platform.processor() or ref.platform.machine(),
               "torch": torch.__version__, "threads": args.threads, "calls": args.calls,
               "paths": summary}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
