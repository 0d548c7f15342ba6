#!/usr/bin/env python3
"""The spread of a recipe over seeds: reads the Table 1 outputs of each run (table1.json,
lip_sync.json, controllability.json, silence.json, run.json) and writes one row per run, the
mean and the worst run beside issue 42's targets, as OUT.md and OUT.json.

Usage: seed_study.py OUT RUN [RUN ...]   (tools/seed_study.sh trains and evaluates the runs)

Ratios are against the mean face's row of the same table. "Worst" is the highest error and
the lowest score over the runs. The CPU and its path (VQFACE_CPU) are named in the output.
"""
import json
import os
import platform
import statistics
import sys

# key: (label, lower is better, target of the mean, target of the worst run)
METRICS = [
    ("stage1_lve", "stage-1 LVE ÷ mean face", True, 0.22, 0.22),
    ("mve", "model MVE ÷ mean face", True, 0.52, 0.52),
    ("lve", "model LVE ÷ mean face", True, 0.30, 0.30),
    ("jaw_correlation", "jaw correlation (test)", False, 0.83, 0.80),
    ("jaw_amplitude", "jaw amplitude (test)", None, None, None),
    ("swaps", "emotion swaps", False, 0.85, 0.80),
    ("own_sentence", "own-sentence emotion", False, 0.88, 0.88),
    ("identity_kept", "identity under swaps", False, 1.0, 1.0),
    ("silence", "silence jaw std ÷ speech", True, 0.15, 0.15),
    ("noise", "noise jaw std ÷ speech", True, 0.15, 0.15),
    ("diversity", "Diversity (m)", None, None, None),
]


def load(path):
    with open(path) as f:
        return json.load(f)


# Table 1's row name of each variant (`vqface::eval::rows::variant_label`).
VARIANT_ROWS = {"full": "full", "no-st": "without s,t", "no-qtop": "without Q_top",
                "no-st-qtop": "without s,t,Q_top"}


def measure(run):
    """One run's figures, from the files `eval --table1` wrote into it."""
    table = load(os.path.join(run, "table1.json"))
    row = {r["model"]: r for r in table}
    cfg = load(os.path.join(run, "run.json"))
    variant = cfg.get("stage1", {}).get("variant", "full")
    name = "vqface, " + VARIANT_ROWS.get(variant, variant)
    if name not in row:
        sys.exit(f"seed_study: {run}/table1.json has no row {name!r} (run.json: variant {variant})")
    model, stage1, mean = row[name], row["stage-1 reconstruction"], row["mean face"]
    sync = load(os.path.join(run, "lip_sync.json"))["sync"]
    jaw = next(s for s in sync if s["part"] == "test" and s["source"].startswith("vqface"))
    control = load(os.path.join(run, "controllability.json"))
    quiet = load(os.path.join(run, "silence.json"))["quiet"]
    return {
        "run": run,
        "seeds": [cfg["train1"]["seed"], cfg["train2"]["seed"]],
        "stage1_lve": stage1["lve"] / mean["lve"],
        "mve": model["mve"] / mean["mve"],
        "lve": model["lve"] / mean["lve"],
        "jaw_correlation": jaw["jaw_correlation"],
        "jaw_amplitude": jaw["jaw_amplitude"],
        "swaps": control["emotion_swap_success"],
        "own_sentence": control["emotion_own_sentence"],
        "identity_kept": control["subject_swap_success"],
        "silence": quiet[0]["jaw_std_ratio"],
        "noise": quiet[1]["jaw_std_ratio"],
        "diversity": model["diversity"],
    }


def summary(rows):
    """Mean and worst of every metric, and whether each meets its targets."""
    out = {}
    for key, _, lower, t_mean, t_worst in METRICS:
        values = [r[key] for r in rows]
        mean = statistics.fmean(values)
        worst = (max if lower else min)(values) if lower is not None else None
        met = None
        if t_mean is not None:
            ok = (lambda v, t: v <= t) if lower else (lambda v, t: v >= t)
            met = ok(mean, t_mean) and ok(worst, t_worst)
        out[key] = {"mean": mean, "worst": worst, "std": statistics.pstdev(values), "met": met}
    return out


def cpu():
    name, flags = platform.processor() or platform.machine(), ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name") and name in ("", platform.machine(), "x86_64"):
                name = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                flags = line
                break
    except OSError:
        pass
    best = "avx512" if " avx512f" in flags else "avx2" if " avx2" in flags else "portable"
    return {"cpu": name, "best_path": best, "VQFACE_CPU": os.environ.get("VQFACE_CPU", "auto")}


def markdown(rows, summ, machine):
    head = "| run | seeds | " + " | ".join(label for _, label, *_ in METRICS) + " |"
    lines = [
        "Seed study: %d runs on %s (best CPU path %s, VQFACE_CPU=%s); SYNTHETIC." % (
            len(rows), machine["cpu"], machine["best_path"], machine["VQFACE_CPU"]),
        "",
        head,
        "|" + "---|" * (len(METRICS) + 2),
    ]
    fmt = lambda k, v: ("%.3e" % v) if k == "diversity" else ("%.3f" % v)
    for r in rows:
        cells = [fmt(k, r[k]) for k, *_ in METRICS]
        lines.append("| %s | %s | %s |" % (os.path.basename(r["run"].rstrip("/")), r["seeds"], " | ".join(cells)))
    for what in ("mean", "worst"):
        cells = [fmt(k, summ[k][what]) if summ[k][what] is not None else "–" for k, *_ in METRICS]
        lines.append("| **%s** | | %s |" % (what, " | ".join(cells)))
    targets = []
    for k, label, lower, t_mean, t_worst in METRICS:
        if t_mean is None:
            continue
        sign = "≤" if lower else "≥"
        state = "met" if summ[k]["met"] else "MISSED"
        targets.append("- %s: mean %s %.2f, worst %s %.2f: %s" % (label, sign, t_mean, sign, t_worst, state))
    return "\n".join(lines + ["", "Targets (issue 42):"] + targets) + "\n"


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    out, runs = sys.argv[1], sys.argv[2:]
    rows = [measure(r) for r in runs]
    summ = summary(rows)
    machine = cpu()
    with open(out + ".json", "w") as f:
        json.dump({"machine": machine, "runs": rows, "summary": summ}, f, indent=2)
    text = markdown(rows, summ, machine)
    with open(out + ".md", "w") as f:
        f.write(text)
    print(text, end="")
    print("wrote %s.md and %s.json" % (out, out))


if __name__ == "__main__":
    main()
