"""Reads criterion's medians and a PyTorch reference JSON; prints the table tools/bench.sh
shows and optionally writes the figures as JSON. Usage: bench_report.py CRITERION_DIR
[TORCH_JSON|""] [OUT_JSON|""] [SINCE].

SINCE (Unix seconds, what tools/bench.sh passes): estimates written before it belong to an
earlier sitting (criterion keeps every bench's last run in the same folder, and `--only` runs
some of them) and are left out, so no figure of another sitting is shown as this run's."""
import datetime
import json
import os
import platform
import sys

CRIT, TORCH, OUT = sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "", sys.argv[3] if len(sys.argv) > 3 else ""
SINCE = float(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[4] else None
STORED = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "bench", "torch_reference_2core_xeon_avx512.json")
LOOKUP_FLOPS = 2 * 16384 * 256 * 256  # the distance matmul of N = 16384, K = 256, D = 256

# key: (criterion group/bench path, PyTorch timings key, what)
KEYS = [
    ("stage1_train_step_b16_t256_s", "stage1_paper/train_step_b16_t256", "stage1_train_step_B16_T256", "stage-1 training step, paper, B = 16, T = 256"),
    ("stage1_forward_b1_t256_s", "stage1_paper/forward_b1_t256", "stage1_infer_B1_T256", "stage-1 forward, paper, B = 1, T = 256"),
    ("stage2_generate_10s_s", "stage2_paper/generate_10s_one_window", "stage2_infer_B1_T250", "stage-2 generation of 10 s (features given)"),
    ("flame_256_frames_s", "flame/decode_sequence_host_256_frames", None, "FLAME decoding, 256 frames"),
    ("quick_train_step_s", "stage1_quick/train_step_b16_t256", None, "stage-1 training step, quick, B = 16, T = 256"),
    ("quick_train_step_burn_attention_s", "stage1_quick_burn_attention/train_step_b16_t256", None, "  the same through burn's decomposed attention"),
]


def median_s(path):
    f = os.path.join(CRIT, path, "new", "estimates.json")
    if not os.path.exists(f) or (SINCE is not None and os.path.getmtime(f) < SINCE):
        return None
    return json.load(open(f))["median"]["point_estimate"] / 1e9


def torch_figures(path):
    d = json.load(open(path))
    out = {}
    timings = d.get("timings", {})
    for key, _, tkey, _ in KEYS:
        # PyTorch's best form: inference is timed with and without its fused transformer
        # fast path, and either can be the faster one on a given machine.
        forms = [timings[k]["median_s"] for k in (tkey, "%s_no_fastpath" % tkey) if tkey and k in timings]
        if forms:
            out[key] = min(forms)
    best = [c["gflops"] for c in d.get("codebook_lookup", []) if c["N"] == 16384 and c["K"] == 256]
    if best:
        out["codebook_lookup_gflops"] = max(best)
    return out, d.get("created_utc", "?"), d.get("env", {}).get("cpu", "?")


def flops(path):
    """FLOPs of one call, as the bench recorded them from the model's shapes (vqvae2::flops)."""
    f = os.path.join(CRIT, path, "flops.json")
    return json.load(open(f))["flops"] if os.path.exists(f) else None


# The roofline: each path's achieved rate as a share of the matmul rate of this sitting
# (burn's 2048² product), with issue 46's targets.
ROOFLINE = [
    ("stage1_train_step_b16_t256", "stage1_paper/train_step_b16_t256", 0.45),
    ("stage1_forward_b1_t256", "stage1_paper/forward_b1_t256", 0.30),
    ("stage2_generate_10s", "stage2_paper/generate_10s_one_window", 0.30),
    ("codebook_lookup", "codebook_lookup/matmul_k256/16384", 0.60),
    ("quick_train_step", "stage1_quick/train_step_b16_t256", None),
]
PROBE = "gemm_probe/matmul_2048"


def roofline():
    """{key_gflops, key_peak_share} per path measured in this sitting, and the printed rows."""
    out, rows = {}, []
    t, f = median_s(PROBE), flops(PROBE)
    peak = f / t / 1e9 if t and f else None
    out["gemm_2048_gflops"] = peak
    for key, path, target in ROOFLINE:
        t, f = median_s(path), flops(path)
        if not (t and f):
            continue
        rate = f / t / 1e9
        out["%s_gflops" % key] = rate
        share = rate / peak if peak else None
        if share is not None:
            out["%s_peak_share" % key] = share
        rows.append((key, f, rate, share, target))
    return out, rows


def gate(path):
    """The clean-call counts of a bench (benches/common/mod.rs), if it ran under the rule."""
    f = os.path.join(CRIT, path, "quiet_gate.json")
    return json.load(open(f)) if os.path.exists(f) else None


ours = {key: median_s(path) for key, path, _, _ in KEYS}
gates = {key: gate(path) for key, path, _, _ in KEYS}
gates["codebook_lookup_gflops"] = gate("codebook_lookup/matmul_k256/16384")
look = median_s("codebook_lookup/matmul_k256/16384")
ours["codebook_lookup_gflops"] = LOOKUP_FLOPS / look / 1e9 if look else None
measured_together = bool(TORCH)
ref_path = TORCH if TORCH else STORED
torch, created, cpu = torch_figures(ref_path) if os.path.exists(ref_path) else ({}, "?", "?")

print()
print("vqface (criterion medians, this run) beside PyTorch 2 threads (%s, %s, %s)" % (
    "measured in this sitting" if measured_together else "STORED reference, NOT measured together", cpu, created))
print("%-48s %12s %12s %9s  %s" % ("path", "vqface", "PyTorch", "ratio", "vqface calls kept / discarded"))
print("(PyTorch inference: the faster of its runs with and without the transformer fast path)")
ratio = {}
for key, _, _, what in KEYS + [("codebook_lookup_gflops", None, None, "codebook lookup N=16384 K=256 D=256 (GFLOP/s)")]:
    o, t = ours.get(key), torch.get(key)
    r = None
    if o and t:
        # Times: vqface / PyTorch (lower is better); GFLOP/s: vqface / PyTorch (higher is better).
        r = o / t
        ratio[key] = r
    fmt = (lambda x: "%.4g" % x if x is not None else "-")
    g = gates.get(key)
    kept = ("%d / %d%s" % (g["kept"], g["discarded"], ", %d unclean counted" % g["counted_unclean"] if g["counted_unclean"] else "")) if g else "not gated"
    print("%-48s %12s %12s %9s  %s" % (what, fmt(o), fmt(t), ("%.2f×" % r) if r else "-", kept))
print("(both sides keep only the calls during which other processes and the hypervisor used at most")
print(" max(2 jiffies, 0.15 x the call's time) of CPU: the reference script's rule; VQFACE_BENCH_NO_WAIT=1 keeps all)")
if not measured_together:
    print("(ratios against a stored reference move with the machine; run with --torch PYTHON for same-sitting ratios)")
roof, roof_rows = roofline()
print()
print("roofline: FLOPs of one call counted from the model's shapes (vqvae2::flops), the rate achieved,")
print("and its share of this sitting's matmul rate (burn flex, 2048 x 2048 x 2048: %s GFLOP/s)" % (
    "%.1f" % roof["gemm_2048_gflops"] if roof["gemm_2048_gflops"] else "not measured (run the gemm_probe bench)"))
print("%-32s %12s %10s %10s %8s" % ("path", "GFLOP/call", "GFLOP/s", "of peak", "target"))
for key, f, rate, share, target in roof_rows:
    verdict = ""
    if share is not None and target is not None:
        verdict = " met" if share >= target else " MISSED"
    print("%-32s %12.3f %10.1f %10s %8s%s" % (
        key, f / 1e9, rate, "%.0f%%" % (100 * share) if share is not None else "-",
        "%.0f%%" % (100 * target) if target else "-", verdict))
if OUT:
    doc = {
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": platform.processor() or platform.machine(),
        "units": "seconds (medians) except codebook_lookup_gflops",
        **{k: v for k, v in ours.items()},
        **roof,
        "quiet_gate": {k: v for k, v in gates.items() if v},
    }
    if measured_together:
        doc["torch"] = torch
        doc["ratio"] = ratio
    else:
        doc["torch_stored"] = {"path": os.path.abspath(ref_path), "created_utc": created, **torch}
    json.dump(doc, open(OUT, "w"), indent=2)
    print("wrote", OUT)
